"""MAVLink 2 signing against a simulated car (`python -m hil.vehicle` with signing.key in its data
dir): a client without the key, with the wrong key, or replaying captured signed frames (also
after a reboot) cannot arm, change a parameter, upload or start a script; the keyed client can."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from groundstation.fleet.link import dialect_name

ROOT = Path(__file__).resolve().parents[2]
KEY = bytes(range(7, 39))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client:
    """The keyed GCS (signed heartbeats at 5 Hz) plus unsigned / wrong-key senders on the same socket."""

    def __init__(self, port: int) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, source_component=190,
                                               dialect=dialect_name(), retries=50)
        self.conn.setup_signing(KEY, sign_outgoing=True)
        cls = type(self.conn.mav)
        self.unkeyed = cls(None, srcSystem=255, srcComponent=190)
        self.wrong = cls(None, srcSystem=255, srcComponent=190)
        self.wrong.signing.secret_key = bytes(32 - i for i in range(32))
        self.wrong.signing.sign_outgoing = True
        self.wrong.signing.timestamp = int((time.time() - 1420070400) * 1e5) + 10**9   # far in the future
        self.msgs: list[Any] = []
        self._next_hb = 0.0

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if time.monotonic() >= self._next_hb:
                self._next_hb = time.monotonic() + 0.2
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)
            m = self.conn.recv_msg()
            if m is None:
                time.sleep(0.005)
            elif m.get_type() != "BAD_DATA":
                self.msgs.append(m)

    def mark(self) -> int:
        return len(self.msgs)

    def got(self, since: int, kind: str, **match: Any) -> list[Any]:
        return [m for m in self.msgs[since:] if m.get_type() == kind
                and all(getattr(m, k) == v for k, v in match.items())]

    def armed(self) -> bool:
        hb = [m for m in self.msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]
        return bool(hb[-1].base_mode & 128)

    def raw(self, mav: Any, msg: Any) -> bytes:
        buf = msg.pack(mav)
        self.conn.write(buf)
        return buf

    def arm_msg(self, mav: Any, arm: float = 1.0) -> Any:
        return mav.command_long_encode(1, 1, 400, 0, arm, 0, 0, 0, 0, 0, 0)

    def param(self, name: str) -> float:
        i = self.mark()
        self.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
        self.pump(1.0)
        pv = self.got(i, "PARAM_VALUE", param_id=name)
        assert pv, f"no PARAM_VALUE for {name} from the keyed client"
        return pv[-1].param_value


@pytest.fixture
def car(tmp_path: Path, micropython: str):
    data = tmp_path / "car"
    data.mkdir()
    (data / "signing.key").write_bytes(KEY)
    port = _free_port()
    env = dict(os.environ, MAVLINK20="1")
    proc = subprocess.Popen([sys.executable, "-m", "hil.vehicle", "--link", f"tcpin:127.0.0.1:{port}", "--data",
                             str(data), "--speedup", "2"], cwd=str(ROOT), env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(0.5)
        c = Client(port)
        c.pump(1.5)
        assert c.got(0, "HEARTBEAT"), "no heartbeat from the car"
        yield c
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_signing_rejects_unkeyed_wrong_key_and_replayed_commands(car: Client) -> None:
    c = car
    assert all(m._signed for m in c.got(0, "HEARTBEAT")), "the car does not sign its frames"
    assert not c.armed()
    # no key / wrong key: arm, mode, parameter, mission upload, script start all ignored
    for mav in (c.unkeyed, c.wrong):
        i = c.mark()
        for _ in range(3):
            c.raw(mav, c.arm_msg(mav))
            c.raw(mav, mav.command_long_encode(1, 1, 176, 0, 1, 1, 0, 0, 0, 0, 0))          # DO_SET_MODE
            c.raw(mav, mav.command_long_encode(1, 1, 31050, 0, 5, 0, 0, 0, 0, 0, 0))        # SCRIPT_START
            c.raw(mav, mav.param_set_encode(1, 1, b"SPD_MAX", 4.5, 9))
            c.raw(mav, mav.mission_count_encode(1, 1, 2, 0))
            c.pump(0.4)
        c.pump(1.2)
        assert not c.got(i, "COMMAND_ACK"), "the car answered a command it should have dropped"
        assert not c.got(i, "MISSION_REQUEST_INT") and not c.got(i, "MISSION_REQUEST")
        assert not c.armed()
    assert c.param("SPD_MAX") == pytest.approx(2.0)

    # positive control: the keyed client arms, and we capture that signed frame
    i = c.mark()
    msg = c.arm_msg(c.conn.mav)
    c.conn.mav.send(msg)
    captured_arm = bytes(msg.get_msgbuf())
    c.pump(1.5)
    assert [a.result for a in c.got(i, "COMMAND_ACK", command=400)] == [0]
    assert c.armed()
    pmsg = c.conn.mav.param_set_encode(1, 1, b"SPD_MAX", 1.5, 9)
    c.conn.mav.send(pmsg)
    captured_param = bytes(pmsg.get_msgbuf())
    c.pump(0.5)
    assert c.param("SPD_MAX") == pytest.approx(1.5)
    c.conn.mav.send(c.conn.mav.param_set_encode(1, 1, b"SPD_MAX", 2.0, 9))
    c.conn.mav.command_long_send(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)                          # disarm
    c.pump(1.5)
    assert not c.armed() and c.param("SPD_MAX") == pytest.approx(2.0)

    # replay of the captured signed frames: dropped (timestamp not newer than the last accepted)
    i = c.mark()
    for _ in range(3):
        c.conn.write(captured_arm)
        c.conn.write(captured_param)
        c.pump(0.4)
    c.pump(1.2)
    assert not c.got(i, "COMMAND_ACK", command=400), "a replayed arm was answered"
    assert not c.armed() and c.param("SPD_MAX") == pytest.approx(2.0)

    # ... and still dropped after the car reboots (the signing timestamp is persisted)
    i = c.mark()
    c.conn.mav.command_long_send(1, 1, 246, 0, 1, 0, 0, 0, 0, 0, 0)                          # reboot
    c.pump(3.0)
    boots = [m.text for m in c.got(i, "STATUSTEXT") if "boot" in m.text]
    assert boots and "boot 2" in boots[-1], f"car did not reboot: {boots}"
    i = c.mark()
    for _ in range(3):
        c.conn.write(captured_arm)
        c.pump(0.4)
    c.pump(1.0)
    assert not c.got(i, "COMMAND_ACK", command=400) and not c.armed(), "a replayed arm worked after a reboot"

"""End to end: pymavlink (tailbot dialect) talks to `python -m hil.vehicle` (firmware under real
MicroPython + kinematic car) over tcpin, like a GCS talks to a SITL."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent.parent
SPEEDUP = 3.0          # simulated seconds per wall second
HB_WALL_S = 0.05       # GCS heartbeat period (wall) -> 0.25 s simulated
SYSID = 3


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Gcs:
    """Single-threaded GCS: every wait pumps heartbeats (unless muted) and collects messages."""

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil

        from protocol.dialect import ensure_dialect

        ensure_dialect()
        deadline = time.time() + 10
        while True:
            try:
                self.m = mavutil.mavlink_connection(url, dialect="tailbot", source_system=255, source_component=190)
                break
            except OSError:
                if time.time() > deadline:
                    raise
                time.sleep(0.1)
        self.heartbeats = True
        self.next_hb = 0.0
        self.seen: list = []

    def pump(self, seconds: float, until=None):
        end = time.time() + seconds
        while time.time() < end:
            now = time.time()
            if self.heartbeats and now >= self.next_hb:
                self.next_hb = now + HB_WALL_S
                self.m.mav.heartbeat_send(6, 8, 0, 0, 0)
            msg = self.m.recv_match(blocking=True, timeout=0.01)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self.seen.append(msg)
            if until is not None and until(msg):
                return msg
        return None

    def wait(self, mtype: str, seconds: float = 5.0, cond=None):
        return self.pump(seconds, lambda m: m.get_type() == mtype and (cond is None or cond(m)))

    def command(self, cmd: int, *params: float):
        p = list(params) + [0.0] * (7 - len(params))
        self.m.mav.command_long_send(SYSID, 1, cmd, 0, *p)
        return self.wait("COMMAND_ACK", 5.0, lambda a: a.command == cmd)

    def upload(self, script) -> int:
        from protocol import script as S

        items = S.to_mission_items(script, SYSID, 1)
        self.m.mav.mission_count_send(SYSID, 1, len(items), 0)
        end = time.time() + 10
        while time.time() < end:
            msg = self.pump(1.0, lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"))
            if msg is None:
                continue
            if msg.get_type() == "MISSION_ACK":
                return msg.type
            it = items[msg.seq]
            self.m.mav.mission_item_int_send(SYSID, 1, it["seq"], it["frame"], it["command"], it["current"],
                                             it["autocontinue"], it["param1"], it["param2"], it["param3"],
                                             it["param4"], it["x"], it["y"], it["z"], it["mission_type"])
        raise AssertionError("mission upload did not finish")


@pytest.fixture()
def vehicle(micropython: str, tmp_path: Path):
    port = _free_port()
    trace = tmp_path / "trace.jsonl"
    data = tmp_path / "data"
    proc = subprocess.Popen([sys.executable, "-m", "hil.vehicle", "--link", f"tcpin:127.0.0.1:{port}", "--id",
                             str(SYSID), "--speedup", str(SPEEDUP), "--trace", str(trace), "--data", str(data)],
                            cwd=str(ROOT), stderr=subprocess.PIPE, text=True)
    gcs = Gcs(f"tcp:127.0.0.1:{port}")
    yield gcs, trace, data
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()


def _trace(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


@pytest.mark.micropython
@pytest.mark.slow
def test_gcs_session_against_simulated_vehicle(vehicle) -> None:
    from protocol import messages as M
    from protocol.script import Script, Segment

    gcs, trace_path, data = vehicle
    t0 = time.time()
    hb = gcs.wait("HEARTBEAT", 5.0, lambda m: m.get_srcSystem() == SYSID)
    assert hb is not None and time.time() - t0 < 5.0, "no HEARTBEAT within 5 s"
    assert hb.type == M.MAV_TYPE_GROUND_ROVER and hb.custom_mode == M.TAILBOT_MODE_IDLE

    # full parameter list
    gcs.m.mav.param_request_list_send(SYSID, 1)
    params: dict[str, float] = {}
    count = None

    def _pv(m):
        nonlocal count
        if m.get_type() == "PARAM_VALUE":
            params[m.param_id] = m.param_value
            count = m.param_count
        return count is not None and len(params) == count

    assert gcs.pump(10.0, _pv) is not None, f"param list incomplete: {len(params)} of {count}"
    for name in ("SYSID_THISMAV", "FS_GCS_TIMEOUT", "FS_POSE_TIMEOUT", "SPD_DRAG", "SPD_STRIKE", "STEER_MAX",
                 "WHEELBASE", "TAIL_LEN", "FENCE_X", "FENCE_Y", "PP_LOOKAHEAD", "SIGN_REQUIRE"):
        assert name in params, name
    assert params["SYSID_THISMAV"] == SYSID and params["FS_GCS_TIMEOUT"] == 1.0

    # PARAM_SET round trip, persisted across a reboot
    gcs.m.mav.param_set_send(SYSID, 1, b"SPD_DRAG", 0.5, M.MAV_PARAM_TYPE_REAL32)
    pv = gcs.wait("PARAM_VALUE", 5.0, lambda m: m.param_id == "SPD_DRAG")
    assert pv is not None and abs(pv.param_value - 0.5) < 1e-6
    assert json.loads((data / "params.json").read_text())["SPD_DRAG"] == 0.5
    ack = gcs.command(M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("STATUSTEXT", 10.0, lambda m: "boot 2" in m.text) is not None, "no reboot"
    gcs.m.mav.param_request_read_send(SYSID, 1, b"SPD_DRAG", -1)
    pv = gcs.wait("PARAM_VALUE", 5.0, lambda m: m.param_id == "SPD_DRAG")
    assert pv is not None and abs(pv.param_value - 0.5) < 1e-6, "PARAM_SET not persisted across reboot"

    # a generous GCS timeout while scripts run, so a stall of this test process under CI load cannot trip it
    gcs.m.mav.param_set_send(SYSID, 1, b"FS_GCS_TIMEOUT", 5.0, M.MAV_PARAM_TYPE_REAL32)
    assert gcs.wait("PARAM_VALUE", 5.0, lambda m: m.param_id == "FS_GCS_TIMEOUT" and m.param_value == 5.0)

    # upload a script; a NaN in a command is denied and nothing moves
    scr = Script(5, [Segment("LINE", 0.4, 0, 10.0, 0.0, 0.8, 0.0), Segment("HOLD", 0.0, 6, 0.5)])
    assert gcs.upload(scr) == M.MAV_MISSION_ACCEPTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == M.MAV_RESULT_ACCEPTED
    gcs.seen.clear()
    ack = gcs.command(M.TAILBOT_CMD_SCRIPT_START, math.nan)
    assert ack.result == M.MAV_RESULT_DENIED
    txt = gcs.wait("STATUSTEXT", 3.0, lambda m: "not finite" in m.text)
    assert txt is not None, "no STATUSTEXT reason for the denied command"
    gcs.pump(0.3)
    assert all(r["speed"] == 0.0 for r in _trace(trace_path)), "the car moved after a denied command"

    # run it, with progress
    gcs.seen.clear()
    assert gcs.command(M.TAILBOT_CMD_SCRIPT_START, 5.0).result == M.MAV_RESULT_ACCEPTED
    done = gcs.wait("TAILBOT_SCRIPT_STATUS", 20.0, lambda m: m.script_id == 5 and m.state >= M.TAILBOT_SCRIPT_DONE)
    assert done is not None and done.state == M.TAILBOT_SCRIPT_DONE, done
    prog = [m.progress for m in gcs.seen if m.get_type() == "TAILBOT_SCRIPT_STATUS" and m.segment == 1
            and m.state == M.TAILBOT_SCRIPT_RUNNING]
    assert len(prog) >= 3 and prog == sorted(prog), prog
    segs = {m.segment for m in gcs.seen if m.get_type() == "TAILBOT_SCRIPT_STATUS"}
    assert {1, 2} <= segs
    last = _trace(trace_path)[-1]
    assert abs(last["x"] - 0.8) < 0.08 and abs(last["y"]) < 0.05, last
    # exactly once: a second start of id 5 is acknowledged but does not run again
    gcs.command(M.TAILBOT_CMD_SCRIPT_START, 5.0)
    log = gcs.wait("TAILBOT_EXEC_LOG", 5.0, lambda m: m.script_id == 5)
    assert log is not None and log.runs == 1

    # heartbeat loss -> motors stop within FS_GCS_TIMEOUT (back to the default 1 s) of simulated time
    gcs.m.mav.param_set_send(SYSID, 1, b"FS_GCS_TIMEOUT", 1.0, M.MAV_PARAM_TYPE_REAL32)
    assert gcs.wait("PARAM_VALUE", 5.0, lambda m: m.param_id == "FS_GCS_TIMEOUT" and m.param_value == 1.0)
    assert gcs.upload(Script(6, [Segment("LINE", 0.3, 0, 30.0, 0.0, 2.2, 0.0)])) == M.MAV_MISSION_ACCEPTED
    assert gcs.command(M.TAILBOT_CMD_SCRIPT_START, 6.0).result == M.MAV_RESULT_ACCEPTED
    gcs.pump(0.3)
    gcs.heartbeats = False
    st = gcs.wait("TAILBOT_SCRIPT_STATUS", 10.0, lambda m: m.script_id == 6 and m.state == M.TAILBOT_SCRIPT_FAILED)
    assert st is not None and st.reason == M.TAILBOT_FAULT_LINK_LOST
    gcs.pump(0.2)
    rows = _trace(trace_path)
    last_rx = max(i for i, r in enumerate(rows) if r["gcs_rx"] > 0)
    assert rows[last_rx]["speed"] != 0.0, "was not moving when the link went quiet"
    stop = next(i for i in range(last_rx, len(rows)) if rows[i]["speed"] == 0.0)
    lag = (rows[stop]["t"] - rows[last_rx]["t"]) * 1e-6
    assert 0.9 <= lag <= 1.0 + 0.011, f"motors stopped {lag:.3f} s (sim) after the last heartbeat"

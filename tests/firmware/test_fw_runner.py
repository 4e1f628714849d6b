"""hil.firmware_runner: the lockstep JSON-lines link to the firmware process (MicroPython and CPython)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.firmware_runner import FirmwareError, FirmwareProcess
from protocol import codec

SENS = {"odo": 0.0, "gyro": 0.0, "hall": 0, "esc": {"rpm": 0.0, "volts": 7.4, "amps": 0.0}}


def _msgs(parser: codec.Parser, tx: bytes) -> list:
    parser.feed(tx)
    out = []
    while (m := parser.get()) is not None:
        out.append(m)
    return out


@pytest.mark.micropython
@pytest.mark.parametrize("python", ["micropython", "cpython"])
def test_hello_tick_reboot_and_persistence(python: str, micropython: str, tmp_path: Path) -> None:
    gcs = codec.Packer(255, 190)
    parser = codec.Parser()
    fw = FirmwareProcess(4, tmp_path / "d", python=python)
    hello = fw.start()
    framed = {"frames": 1} if python == "micropython" else {}    # framed sim-link lines: MicroPython only
    assert hello == {"hello": "tailbot", "tick_us": 10000, "sysid": 4, **framed}
    act, tx = fw.tick(0, SENS, gcs.pack("PARAM_SET", target_system=4, target_component=1, param_id="TAIL_LEN",
                                       param_value=0.9, param_type=9))
    assert act == {"speed": 0.0, "steer": 0.0, "hook": 0, "led": 1}
    names = [m.name for m in _msgs(parser, tx)]
    assert "HEARTBEAT" in names and "PARAM_VALUE" in names
    fw.reboot()
    assert fw.boots == 2
    _, tx = fw.tick(0, SENS, gcs.pack("PARAM_REQUEST_READ", target_system=4, target_component=1,
                                      param_id="TAIL_LEN", param_index=-1))
    pv = [m for m in _msgs(parser, tx) if m.name == "PARAM_VALUE"]
    assert pv and abs(pv[0].fields["param_value"] - 0.9) < 1e-6
    # firmware-requested reboot: the runner restarts it transparently
    fw.tick(10000, SENS, gcs.pack("COMMAND_LONG", target_system=4, target_component=1, command=246, param1=1.0))
    assert fw.boots == 3
    _, tx = fw.tick(0, SENS, b"")
    texts = [m.fields["text"] for m in _msgs(parser, tx) if m.name == "STATUSTEXT"]
    assert any(b"boot 3" in t for t in texts), texts
    fw.close()
    assert fw.proc is None


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="sysid"):
        FirmwareProcess(0, tmp_path)
    with pytest.raises(FirmwareError, match="unknown python"):
        FirmwareProcess(1, tmp_path, python="jython").start()
    fw = FirmwareProcess(1, tmp_path, python="cpython")
    with pytest.raises(FirmwareError, match="not started"):
        fw.tick(0, SENS, b"")


def test_an_interrupted_exchange_does_not_desynchronise_the_lockstep(tmp_path: Path) -> None:
    """A tick written but never read (Ctrl-C between write and read) leaves a stale answer; the next
    tick skips it instead of failing with 'answered tick X for tick Y'."""
    import json

    fw = FirmwareProcess(2, tmp_path / "d", python="cpython")
    fw.start()
    try:
        fw.tick(0, SENS, b"")
        assert fw.proc is not None and fw.proc.stdin is not None
        fw.proc.stdin.write(json.dumps({"t": 10000, "odo": 0.0, "gyro": 0.0, "hall": 0, "rx": ""}) + "\n")
        fw.proc.stdin.flush()                          # the answer to t=10000 is never read
        act, _ = fw.tick(20000, SENS, b"")
        assert set(act) == {"speed", "steer", "hook", "led"}
        fw.tick(30000, SENS, b"")                       # and the exchange stays in step afterwards
    finally:
        fw.close()


def test_firmware_runs_in_its_own_session_so_a_terminal_ctrl_c_does_not_kill_it(tmp_path: Path) -> None:
    import os

    fw = FirmwareProcess(3, tmp_path / "d", python="cpython")
    fw.start()
    try:
        assert fw.proc is not None
        assert os.getpgid(fw.proc.pid) != os.getpgid(0)
    finally:
        fw.close()


@pytest.mark.micropython
def test_framed_and_plain_sim_link_lines_mix_under_micropython(micropython: str, tmp_path: Path) -> None:
    """The sim HAL reads "@" + 4 hex digits + line (one read for the header, one for the line, into its
    line buffer, grown once for a line longer than it) and plain lines alike, skipping blank ones."""
    import json
    import subprocess

    from hil.firmware_runner import FIRMWARE_MAIN, _framed

    def tick(t: int, **extra: object) -> str:
        return json.dumps({"t": t, "odo": 0.0, "gyro": 0.0, "hall": 0, **extra}) + "\n"

    long_line = tick(20000, pad="x" * 900)                         # > LINE_BUF (512): the buffer grows
    stdin = (_framed(tick(0)) + tick(10000) + _framed(long_line) + _framed("\n") + "\n"
             + _framed(tick(30000)) + _framed('{"quit": 1}\n'))
    r = subprocess.run([micropython, str(FIRMWARE_MAIN), "--board", "sim", "--data", str(tmp_path / "d"),
                        "--sysid", "3"], input=stdin, capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stdout[-600:] + r.stderr
    lines = [json.loads(x) for x in r.stdout.splitlines()]
    assert lines[0] == {"hello": "tailbot", "tick_us": 10000, "sysid": 3, "frames": 1}
    assert [x["t"] for x in lines[1:]] == [0, 10000, 20000, 30000]


@pytest.mark.micropython
def test_a_radio_burst_reaches_the_firmware_through_framed_lines(micropython: str, tmp_path: Path) -> None:
    """Sixteen PARAM_REQUEST_READs in one tick (~0.4 kB: several 96-byte {"rx+"} lines, each framed)
    are all answered."""
    gcs = codec.Packer(255, 190)
    burst = b"".join(gcs.pack("PARAM_REQUEST_READ", target_system=4, target_component=1, param_id="TAIL_LEN",
                              param_index=-1) for _ in range(16))
    fw = FirmwareProcess(4, tmp_path / "d", python="micropython")
    try:
        assert fw.start().get("frames") == 1
        parser = codec.Parser()
        _, tx = fw.tick(0, SENS, burst)
        got = [m for m in _msgs(parser, tx) if m.name == "PARAM_VALUE"]
        for k in range(1, 40):
            if len(got) >= 16:
                break
            _, tx = fw.tick(k * 10000, SENS)
            got += [m for m in _msgs(parser, tx) if m.name == "PARAM_VALUE"]
    finally:
        fw.close()
    assert len(burst) > 3 * 96 and len(got) == 16

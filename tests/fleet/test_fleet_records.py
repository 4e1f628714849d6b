"""Run records: tlog readable by pymavlink, kill -9 survival, never-overwritten folders, `tailbot log`."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fleet_fakecar import FakeCar, drive, free_port
from fleet_fakecar import script_items as items

from groundstation.cli import main
from groundstation.errors import BadInput
from groundstation.fleet.link import CarLink
from groundstation.fleet.records import RunRecorder, new_run_dir, read_events
from groundstation.fleet.tlog import read_tlog

ROOT = Path(__file__).resolve().parents[2]


def recorded_run(folder: Path) -> Path:
    port = free_port()
    car = FakeCar(port, sysid=3)
    with RunRecorder(folder) as rec:
        link = CarLink.open("r1", f"tcp:127.0.0.1:{port}", recorder=rec)
        try:
            drive([car, link], lambda: link.session.connected)
            up = link.session.upload(1.0, 42, items(42, n=2))
            drive([car, link], lambda: up.done, t0=1.0)
            st = link.session.start(2.0, 42)
            drive([car, link], lambda: st.done and link.session.progress is not None
                  and link.session.progress.state == 3, t0=2.0)
            for ev in link.session.drain_events():
                rec.event(ev.t, ev.kind, car=ev.car, **ev.data)
            rec.summary({"success": True})
        finally:
            link.close()
            car.close()
    return folder / "run.tlog"


def test_tlog_readable_by_pymavlink_with_both_directions(tmp_path):
    tlog = recorded_run(new_run_dir(tmp_path / "out"))
    msgs = read_tlog(tlog)
    names = {m.get_type() for _, m in msgs}
    assert {"HEARTBEAT", "MISSION_COUNT", "MISSION_REQUEST_INT", "MISSION_ITEM_INT", "MISSION_ACK",
            "COMMAND_LONG", "COMMAND_ACK", "TAILBOT_SCRIPT_STATUS"} <= names
    assert {m.get_srcSystem() for _, m in msgs} == {255, 3}        # GCS and car: both directions
    ts = [t for t, _ in msgs]
    assert ts == sorted(ts) and abs(ts[0] - time.time()) < 60       # real UNIX timestamps
    ev = read_events(tlog.parent / "events.jsonl")
    assert [e["kind"] for e in ev if e["kind"] == "start"] == ["start"]
    assert json.loads((tlog.parent / "summary.json").read_text())["success"] is True
    # mavlogdump (pymavlink's own tool) reads it too
    r = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "MISSION_ACK", str(tlog)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "MISSION_ACK" in r.stdout


def test_tailbot_log_summary(tmp_path, capsys):
    tlog = recorded_run(new_run_dir(tmp_path / "o"))
    assert main(["log", str(tlog), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["systems"].keys() == {"3", "255"}
    assert s["uploads"][0]["script_id"] == 42 and s["uploads"][0]["result"] == "accepted"
    assert s["scripts"]["42"]["state"] == "done" and s["duration_s"] > 0
    assert s["counts"]["MISSION_ITEM_INT"] == 3
    assert main(["log", str(tlog)]) == 0
    assert "upload" in capsys.readouterr().out
    assert main(["log", str(tmp_path / "nope.tlog")]) == 2
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(bytes(range(256)) * 8)
    assert main(["log", str(junk)]) == 2
    assert "no valid MAVLink frames" in capsys.readouterr().err


WRITER = r"""
import sys, time
sys.path.insert(0, {root!r})
from pymavlink.dialects.v20 import common as m
from groundstation.fleet.records import RunRecorder
rec = RunRecorder({folder!r})
mav = m.MAVLink(None, srcSystem=9, srcComponent=1)
i = 0
while True:
    msg = m.MAVLink_heartbeat_message(10, 0, 0, i, 4, 3)
    rec.packet(i * 0.01, msg.pack(mav))
    rec.event(i * 0.01, "tick", n=i)
    i += 1
    if i == 200:
        print("ready", flush=True)
    if i > 200:
        time.sleep(0.001)
"""


def test_kill_minus_9_leaves_readable_logs(tmp_path):
    folder = new_run_dir(tmp_path / "k")
    proc = subprocess.Popen([sys.executable, "-c", WRITER.format(root=str(ROOT), folder=str(folder))],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    msgs = read_tlog(folder / "run.tlog")
    events = read_events(folder / "events.jsonl")
    assert len(msgs) >= 200 and len(events) >= 200
    # every record up to the last is there, in order
    assert [m.custom_mode for _, m in msgs] == list(range(len(msgs)))
    assert [e["n"] for e in events] == list(range(len(events)))


def test_output_folders_never_overwritten(tmp_path):
    a = new_run_dir(base=tmp_path / "runs")
    b = new_run_dir(base=tmp_path / "runs")
    assert a != b and a.parent == b.parent
    RunRecorder(a).close()
    with pytest.raises(BadInput, match="not empty"):
        new_run_dir(a)
    with pytest.raises(FileExistsError):
        RunRecorder(a)                        # even bypassing new_run_dir, files open exclusively
    empty = tmp_path / "empty"
    empty.mkdir()
    assert new_run_dir(empty) == empty


def test_bad_link_url_exits_2_with_one_line(capsys):
    assert main(["params", "--link", "bogus:thing"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "unknown link URL" in err and "tcp:HOST:PORT" in err
    assert main(["params", "--link", "/dev/does-not-exist-xyz"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["params", "--link", "tcp:127.0.0.1:99999"]) == 2


def test_a_summary_written_before_the_last_frames_is_counted_again_at_close(tmp_path):
    """A refused run writes its summary while the heartbeat keeper still sends (until the links close):
    the soak found `run.tlog holds 160 frames, summary.json counted 158`."""
    import json

    from groundstation.fleet.records import RunRecorder

    (tmp_path / "r").mkdir()
    with RunRecorder(tmp_path / "r") as rec:
        rec.packet(0.0, b"\xfd\x00", 0)
        rec.summary({"success": False})
        rec.packet(0.2, b"\xfd\x00", 1)
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["packets"] == 2

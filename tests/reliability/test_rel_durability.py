"""Durability: `kill -9` of a running `tailbot sim` leaves run.tlog and events.jsonl readable to the
last record (pymavlink / json), the firmware processes do not outlive it, and output folders are
never overwritten."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from groundstation.fleet.link import dialect_name

ROOT = Path(__file__).resolve().parents[2]


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def _data_dirs(pids: list[int]) -> list[Path]:
    """The orchestrator's temp folder, from the firmware processes' `--data DIR/<car>` arguments."""
    out = []
    for pid in pids:
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"--data" in argv:
            out.append(Path(argv[argv.index(b"--data") + 1].decode()).parent)
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.split(")")[-1].split()[0] != "Z"


def _frames(path: Path) -> int:
    """Complete tlog records (8-byte timestamp + MAVLink 2 frame) from the start of the file."""
    b = path.read_bytes()
    i = n = 0
    while i + 8 + 12 <= len(b):
        j = i + 8
        assert b[j] == 0xFD, f"record {n} at byte {i} does not start a MAVLink 2 frame"
        size = 8 + 12 + b[j + 1] + (13 if b[j + 2] & 1 else 0)
        if i + size > len(b):
            break                      # a frame torn by the kill: only possible as the last record
        i += size
        n += 1
    return n


def test_kill_9_leaves_readable_records(tmp_path: Path, micropython: str) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "groundstation.cli", "sim", "--no-camera", "--max-time", "120",
                             "--out", str(out), "--link-loss", "0.1"], cwd=str(ROOT),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kids: list[int] = []
    data_dirs: list[Path] = []
    try:
        end = time.monotonic() + 60
        events = out / "events.jsonl"
        while time.monotonic() < end:
            if events.exists() and b'"kind":"script_status"' in events.read_bytes() and \
                    b'"state":"running"' in events.read_bytes():
                break
            assert proc.poll() is None, "tailbot sim ended before it was killed"
            time.sleep(0.2)
        else:
            raise AssertionError("no script running within 60 s")
        kids = _children(proc.pid)
        data_dirs = _data_dirs(kids)
        os.kill(proc.pid, signal.SIGKILL)           # mid-write, no clean-up of any kind
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # the firmware processes see EOF on their stdin and exit by themselves
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.1)
    left = [k for k in kids if _alive(k)]
    for k in left:                                  # never leave them behind, but fail the test
        os.kill(k, signal.SIGKILL)
    assert kids and not left, f"firmware processes {left} outlived the killed run"
    for d in data_dirs:                             # the rig's temp dir outlives a kill -9: remove it
        if d.name.startswith("tailbot-hil-"):
            shutil.rmtree(d, ignore_errors=True)

    lines = (out / "events.jsonl").read_text().splitlines()
    recs = [json.loads(x) for x in lines]           # every line is a whole record: no torn write
    assert len(recs) > 20 and recs[0]["kind"] == "plan"
    assert any(r["kind"] == "dispatch" for r in recs)

    from pymavlink import mavutil

    tlog = out / "run.tlog"
    n_raw = _frames(tlog)
    conn = mavutil.mavlink_connection(str(tlog), dialect=dialect_name())
    n = bad = 0
    last = None
    while (m := conn.recv_msg()) is not None:
        if m.get_type() == "BAD_DATA":
            bad += 1
            continue
        n += 1
        last = m
    assert n > 100 and bad == 0
    assert n == n_raw, f"pymavlink read {n} of {n_raw} complete records"
    assert last is not None and abs(last._timestamp - time.time()) < 120
    assert not (out / "summary.json").exists()      # the run never finished: no fake summary

    # output folders are never overwritten: the same --out again is refused with exit 2
    r = subprocess.run([sys.executable, "-m", "groundstation.cli", "sim", "--no-camera", "--max-time", "1",
                        "--out", str(out)], cwd=str(ROOT), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "not empty" in r.stderr and "never overwritten" in r.stderr
    assert (out / "events.jsonl").read_text().splitlines() == lines


"""Ctrl-C during a HIL run stops every car (emergency stop acknowledged by the firmware) and still writes
the run's records (tlog, events, summary)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.timeout(240)
def test_ctrl_c_stops_every_car_and_keeps_the_logs(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "groundstation.cli", "sim", "paper_fig3_9", "--no-camera",
                             "--out", str(out), "--json"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 150
        events = out / "events.jsonl"
        while time.monotonic() < deadline:                 # wait until a script is running on the car
            if events.exists() and '"script_status"' in events.read_text() and '"running"' in events.read_text():
                break
            assert proc.poll() is None, proc.stderr.read()[-600:]
            time.sleep(0.2)
        else:
            pytest.fail("no script started within 150 s")
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, stderr[-600:]
    doc = json.loads(stdout)
    assert doc["success"] is False and "interrupted" in doc["reason"]
    kinds = [json.loads(line)["kind"] for line in events.read_text().splitlines()]
    assert "interrupted" in kinds and "stop_all" in kinds
    assert json.loads((out / "summary.json").read_text())["reason"] == doc["reason"]
    from pymavlink import mavutil

    from protocol.dialect import ensure_dialect

    ensure_dialect()
    log = mavutil.mavlink_connection(str(out / "run.tlog"), dialect="tailbot")
    estop_sent = estop_acked = False
    while (m := log.recv_match()) is not None:
        if m.get_type() == "COMMAND_LONG" and m.command == 185:
            estop_sent = True
        if m.get_type() == "COMMAND_ACK" and m.command == 185 and m.result == 0:
            estop_acked = True
    assert estop_sent and estop_acked                      # the car acknowledged the emergency stop

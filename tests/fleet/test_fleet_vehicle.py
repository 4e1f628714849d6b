"""End to end against hil.vehicle (the real firmware on a simulated car) over TCP, on the wall clock."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fleet_fakecar import free_port

from groundstation.fleet import compile as C
from groundstation.fleet.dispatch import FINISHED, Dispatcher
from groundstation.fleet.link import CarLink
from groundstation.fleet.records import RunRecorder, new_run_dir
from groundstation.fleet.tlog import summarize

ROOT = Path(__file__).resolve().parents[2]


def micropython_or_cpython() -> str:
    return "micropython" if (Path(sys.executable).parent / "micropython").exists() else "cpython"


@pytest.fixture
def vehicle():
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "hil.vehicle", "--link", f"tcpin:127.0.0.1:{port}", "--id", "4",
                             "--realtime", "--python", micropython_or_cpython()],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 20
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                pytest.fail(f"hil.vehicle did not start: {proc.stderr.read()[-500:]}")
            time.sleep(0.05)
    yield port
    proc.terminate()
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()


def test_session_against_hil_vehicle(vehicle, tmp_path):
    clock = time.monotonic
    with RunRecorder(new_run_dir(tmp_path / "run")) as rec:
        link = CarLink.open("r1", f"tcp:127.0.0.1:{vehicle}", recorder=rec)
        s = link.session
        try:
            assert link.run_until(lambda: s.health.heartbeats >= 2, 10, clock)
            assert s.target[0] == 4 and s.health.heartbeat.type == 10
            fetch = s.fetch_params(clock())
            assert link.run_until(lambda: fetch.done, 15, clock) and fetch.ok, fetch.error
            assert {"SPD_DRAG", "TAIL_LEN", "FS_GCS_TIMEOUT"} <= set(s.params.params)
            op = s.set_param(clock(), "SPD_DRAG", 0.35)
            assert link.run_until(lambda: op.done, 10, clock) and op.ok, op.error
            bad = s.set_param(clock(), "SPD_DRAG", 99.0)                # out of the firmware's range
            assert link.run_until(lambda: bad.done, 15, clock) and not bad.ok
            d = Dispatcher({"r1": s})
            arm = s.arm(clock())
            assert link.run_until(lambda: arm.done, 5, clock) and arm.ok, arm.error
            job = d.dispatch("r1", C.transit((0.0, 0.0, 0.0), (0.4, 0.0), 4242).script, needs_tracking=False)

            def step() -> bool:
                d.poll(clock())
                return d.idle()

            assert link.run_until(step, 20, clock), (job.state, job.reason, s.progress)
            assert job.state == FINISHED, job.reason
            assert s.progress.script_id == 4242 and s.progress.state_name == "done"
        finally:
            link.close()
    summary = summarize(tmp_path / "run" / "run.tlog")
    assert summary["uploads"][0]["script_id"] == 4242 and summary["uploads"][0]["result"] == "accepted"
    assert summary["scripts"]["4242"]["state"] == "done"
    assert {"4", "255"} <= set(summary["systems"])

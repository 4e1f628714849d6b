"""End to end against hil.vehicle (the real firmware on a simulated car) over TCP, on the wall clock."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fleet_fakecar import free_port

from groundstation.fleet.dispatch import FINISHED, Dispatcher
from groundstation.fleet.link import CarLink
from groundstation.fleet.records import RunRecorder, new_run_dir
from groundstation.fleet.tlog import summarize
from groundstation.mocct import recipes as R

ROOT = Path(__file__).resolve().parents[2]


def micropython_or_cpython() -> str:
    return "micropython" if (Path(sys.executable).parent / "micropython").exists() else "cpython"


@pytest.fixture
def vehicle(request, tmp_path):
    port = free_port()
    extra = []
    key = getattr(request, "param", None)
    if key is not None:                          # a provisioned car: signing.key in its data dir
        data = tmp_path / "car-data"
        data.mkdir()
        (data / "signing.key").write_text(key.hex() + "\n")
        extra = ["--data", str(data)]
    proc = subprocess.Popen([sys.executable, "-m", "hil.vehicle", "--link", f"tcpin:127.0.0.1:{port}", "--id", "4",
                             "--realtime", "--python", micropython_or_cpython(), *extra],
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
            job = d.dispatch("r1", R.transit((0.0, 0.0, 0.0), (0.4, 0.0), 4242).script, needs_tracking=False)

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


def test_tailbot_params_cli_against_hil_vehicle(vehicle, capsys):
    from groundstation.cli import main

    url = f"tcp:127.0.0.1:{vehicle}"
    assert main(["params", "--link", url, "--json", "set", "TAIL_LEN", "0.65"]) == 0
    assert '"verified": true' in capsys.readouterr().out
    assert main(["params", "--link", url, "--json", "get", "tail_len"]) == 0
    assert capsys.readouterr().out.strip() == '{"TAIL_LEN": 0.65}'
    assert main(["params", "--link", url, "get", "NO_SUCH"]) == 2
    assert "no parameter NO_SUCH" in capsys.readouterr().err


KEY = bytes(range(100, 132))


@pytest.mark.parametrize("vehicle", [KEY], indirect=True)
def test_signed_link_to_a_provisioned_hil_vehicle(vehicle):
    from groundstation.fleet.ops import Retry
    from groundstation.fleet.session import SessionConfig

    clock = time.monotonic
    cfg = SessionConfig(param_retry=Retry(timeout=0.5, attempts=3))
    link = CarLink.open("r1", f"tcp:127.0.0.1:{vehicle}", sysid=4, config=cfg)      # no key
    try:
        assert link.run_until(lambda: link.session.health.heartbeats >= 1, 10, clock)
        op = link.session.fetch_params(clock())
        link.run_until(lambda: op.done, 10, clock)
        assert not op.ok                                # the car ignores unsigned requests
    finally:
        link.close()
    link = CarLink.open("r1", f"tcp:127.0.0.1:{vehicle}", sysid=4, config=cfg, key=KEY)
    try:
        op = link.session.fetch_params(clock())
        assert link.run_until(lambda: op.done, 15, clock) and op.ok, op.error
        arm = link.session.arm(clock())
        assert link.run_until(lambda: arm.done, 5, clock) and arm.ok
    finally:
        link.close()

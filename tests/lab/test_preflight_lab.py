"""`tailbot preflight` and `tailbot run`'s pre-arm checks against `tailbot sim serve` (the lab path in CI).

Every check passes on the default and on a two-car scenario; each injected failure is caught with
its fix (camera dropout, another firmware build, a wrong signing key, a parameter changed on the
car, a latched emergency stop, an object outside the arena); `tailbot run` does not arm after a
failed preflight and arms after the fix or with `--skip-check` for exactly that check.
"""

from __future__ import annotations

import json
import secrets
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from protocol.build import build_identity
from tests.lab.lab_helpers import ROOT, Server, arm_commands, run_lab

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]


def preflight(server: Server, scenario: str, *extra: str, sign: bool = False) -> tuple[int, dict[str, Any], str]:
    cmd = [sys.executable, "-m", "groundstation.cli", "preflight", scenario, *server.link_args(),
           "--source", server.ready["source"], "--json", *(() if sign else ("--no-sign",)), *extra]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    doc = json.loads(res.stdout) if res.stdout.strip() else {}
    print(f"tailbot preflight {scenario} {' '.join(extra)}: rc {res.returncode}, {doc.get('time_s')} s\n{res.stderr}")
    return res.returncode, doc, res.stderr


def failures(doc: dict[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    return {(c["name"], c["subject"]): c for c in doc["checks"] if c["status"] == "fail"}


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "groundstation.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize("scenario", ["paper_fig3_9", "paper_split"])
def test_every_check_passes_against_sim_serve(scenario: str, micropython: str) -> None:
    srv = Server(scenario)
    try:
        rc, doc, err = preflight(srv, scenario)
    finally:
        srv.stop()
    assert rc == 0 and doc["passed"], err
    names = {c["name"] for c in doc["checks"]}
    assert names == {"camera", "frame_rate", "calibration", "markers", "arena_fit", "seen", "in_arena", "overlap",
                     "link", "build", "signing", "params", "estop", "hall", "timesync", "disk"}
    cars = {c["subject"] for c in doc["checks"] if c["name"] == "build"}
    assert cars == ({"r1"} if scenario == "paper_fig3_9" else {"r1", "r2"})
    assert "preflight passed" in err
    if scenario == "paper_fig3_9":
        assert doc["time_s"] <= 5.0, doc["time_s"]      # connect, camera, every check: the budget


def test_camera_dropout_for_the_whole_check(micropython: str) -> None:
    srv = Server("paper_fig3_9", "--camera-dropout", "0.5:600")      # one stale frame, then nothing
    try:
        rc, doc, err = preflight(srv, "paper_fig3_9")
    finally:
        srv.stop()
    assert rc == 1 and not doc["passed"]
    f = failures(doc)
    assert ("frame_rate", "camera") in f and "stalls" in f[("frame_rate", "camera")]["fix"]
    assert ("seen", "r1") in f and ("seen", "o1") in f and "uncover it" in f[("seen", "o1")]["fix"]
    assert not any(name in ("build", "params", "link") for name, _ in f)         # the cars are fine
    assert "FAIL" in err and "fix:" in err


def test_a_car_built_from_another_tree(tmp_path: Path, micropython: str) -> None:
    tree = tmp_path / "old"
    for d in ("firmware", "protocol"):
        shutil.copytree(ROOT / d, tree / d, ignore=shutil.ignore_patterns("__pycache__"))
    (tree / "firmware" / "executor.py").write_text((tree / "firmware" / "executor.py").read_text() + "\n# v-old\n")
    old = build_identity(tree)
    assert old.firmware != build_identity().firmware
    build = tmp_path / "build.json"
    build.write_text(json.dumps(old.to_json()))
    srv = Server("paper_fig3_9", "--firmware-build", str(build))
    try:
        rc, doc, err = preflight(srv, "paper_fig3_9")
    finally:
        srv.stop()
    assert rc == 1 and doc["failed"] == ["build"], err
    c = failures(doc)[("build", "r1")]
    assert f"other firmware sources ({old.firmware} vs {build_identity().firmware})" in c["measured"]
    assert "tailbot flash" in c["fix"]


def test_a_wrong_signing_key(tmp_path: Path, micropython: str) -> None:
    car_key, lab_key = tmp_path / "car.key", tmp_path / "lab.key"
    for k in (car_key, lab_key):
        k.write_bytes(secrets.token_bytes(32))
        k.chmod(0o600)
    srv = Server("paper_fig3_9", "--key-file", str(car_key))
    try:
        rc, doc, err = preflight(srv, "paper_fig3_9", "--key-file", str(lab_key), "--connect-timeout", "3", sign=True)
    finally:
        srv.stop()
    assert rc == 1 and doc["failed"] == ["link"], err
    c = failures(doc)[("link", "r1")]
    assert "signs with another key" in c["fix"] and "tailbot keys provision" in c["fix"]


def test_object_outside_the_arena(tmp_path: Path, micropython: str) -> None:
    """The world (the scenario's copy served) has o1 beyond the arena's edge, as if someone put it there."""
    from groundstation.scenario import load_scenario
    from groundstation.tracking.camera_model import default_model, write_calibration

    write_calibration(tmp_path / "cam.yaml", default_model(load_scenario("paper_fig3_9")))   # the same lens
    text = (ROOT / "hil" / "scenarios" / "paper_fig3_9.toml").read_text()
    for a, b in (("size = [5.18, 4.27]", "size = [7.0, 4.27]"), ("pose = [-1.00, 1.00, 0.0]", "pose = [2.90, 1.00, 0.0]"),
                 ("[camera]\n", '[camera]\ncalibration = "cam.yaml"\n')):
        assert a in text
        text = text.replace(a, b)
    world = tmp_path / "world.toml"
    world.write_text(text)
    srv = Server(str(world))
    try:
        rc, doc, err = preflight(srv, "paper_fig3_9")
    finally:
        srv.stop()
    assert rc == 1 and doc["failed"] == ["in_arena"], err
    c = failures(doc)[("in_arena", "o1")]
    assert "at (2.90, 1.00)" in c["measured"] and "past the edge" in c["measured"] and "move o1 inside" in c["fix"]


def test_run_refuses_to_arm_until_fixed_or_skipped(tmp_path: Path, micropython: str) -> None:
    """A parameter changed on the car: preflight names it, `tailbot run` refuses (no arm in the tlog);
    --skip-check params arms; the run's budget stop latches the e-stop, which the next preflight names;
    after the fix (TAIL_LEN back, --clear-estop) the run arms."""
    srv = Server("paper_fig3_9")
    url = srv.ready["links"]["r1"]
    try:
        assert cli("params", "--link", url, "set", "TAIL_LEN", "0.5").returncode == 0
        rc, doc, err = preflight(srv, "paper_fig3_9")
        assert rc == 1 and doc["failed"] == ["params"], err
        c = failures(doc)[("params", "r1")]
        assert "TAIL_LEN 0.5 m, the scenario's tail is 0.7 m" in c["measured"]
        assert f"tailbot params --link {url} set TAIL_LEN 0.7" in c["fix"]

        rc1, d1, e1 = run_lab(srv, "paper_fig3_9", tmp_path / "refused")
        assert rc1 == 1 and d1["stopped_by"] == "preflight" and "preflight failed (params)" in d1["reason"], e1
        summary = json.loads((tmp_path / "refused" / "summary.json").read_text())
        assert summary["preflight"]["failed"] == ["params"] and summary["started"] is False
        assert not arm_commands(tmp_path / "refused" / "run.tlog")
        assert "refused to arm" in e1 and "[FAIL] params" in e1

        rc2, d2, e2 = run_lab(srv, "paper_fig3_9", tmp_path / "skipped", "--skip-check", "params", "--max-time", "6")
        assert d2["stopped_by"] == "budget", (d2, e2[-1500:])
        assert d2["preflight"]["skipped"] == ["params"] and d2["preflight"]["passed"]
        assert arm_commands(tmp_path / "skipped" / "run.tlog")

        rc, doc, err = preflight(srv, "paper_fig3_9")                  # the budget stop latched the e-stop
        assert rc == 1 and doc["failed"] == ["params", "estop"], err
        assert "--clear-estop" in failures(doc)[("estop", "r1")]["fix"]

        assert cli("params", "--link", url, "set", "TAIL_LEN", "0.7").returncode == 0
        rc3, d3, e3 = run_lab(srv, "paper_fig3_9", tmp_path / "fixed", "--clear-estop", "--max-time", "6")
        assert d3["stopped_by"] == "budget" and d3["preflight"]["passed"] and not d3["preflight"]["skipped"], e3
        assert arm_commands(tmp_path / "fixed" / "run.tlog")
    finally:
        srv.stop()

"""The lab path in CI: `tailbot run` (wall clock, camera stream, TCP links) against `tailbot sim serve`.

Why: `tailbot run` is the code that meets real cars; here it runs unchanged against simulated cars
and a simulated IP camera, so its guards and stop path are proved where the HIL proves the firmware.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.lab.lab_helpers import Server, arm_commands, run_lab, stop_acks

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]


@pytest.mark.timeout(900)
def test_run_against_sim_serve_reaches_the_goal(tmp_path: Path, micropython: str) -> None:
    srv = Server("paper_fig3_9")
    try:     # ~100 s of wall time on a quiet machine; the budget leaves room for a loaded CI runner
        rc, doc, err = run_lab(srv, "paper_fig3_9", tmp_path / "run", "--max-time", "600", timeout=800)
    finally:
        src, serr = srv.stop()
    assert src == 0, serr[-600:]
    assert rc == 0 and doc["success"], (doc, err[-1500:])
    assert doc["goal_errors"]["o1"] <= 0.30
    assert doc["primitives_executed"] >= 1 and len(doc["primitives"]) == doc["primitives_executed"]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    for key in ("primitives", "replans", "planned", "stopped_by", "goal_errors"):
        assert key in summary
    assert (tmp_path / "run" / "report.png").exists()
    assert "m from g1 (seen" in err                          # progress lines name the distance and age


def test_guards_and_latched_estop_on_the_lab_path(tmp_path: Path, micropython: str) -> None:
    """A camera dropout longer than the tracking limit stops the car (ACK in the tlog); the next run is
    refused until the operator clears the latch; a run over its --max-time stops the car too."""
    # the dropout starts after the run's preflight (which would otherwise refuse the run: camera stalled)
    srv = Server("paper_fig3_9", "--camera-dropout", "30:9")
    try:
        rc1, d1, e1 = run_lab(srv, "paper_fig3_9", tmp_path / "blind")
        rc2, d2, e2 = run_lab(srv, "paper_fig3_9", tmp_path / "latched")
        rc3, d3, e3 = run_lab(srv, "paper_fig3_9", tmp_path / "cleared", "--clear-estop", "--max-time", "8")
    finally:
        src, serr = srv.stop()
    assert src == 0, serr[-600:]
    # 1: tracking lost for > 5 s: every car stopped, the firmware acknowledged it
    assert rc1 == 1 and d1["stopped_by"] == "tracking_lost", (d1, e1[-1200:])
    assert "tracking of" in d1["reason"] and "tracking of" in e1
    assert d1["stop_acknowledged"] == {"r1": True}
    assert stop_acks(tmp_path / "blind" / "run.tlog")
    # 2: the latch holds: refused with the whole reason and the documented action, never armed
    assert rc2 == 1 and "emergency stop is latched" in d2["reason"] and "--clear-estop" in d2["reason"], d2
    assert "--clear-estop" in e2
    # 3: the operator clears it; the run arms and ends on its budget with the car stopped
    assert rc3 == 1 and d3["stopped_by"] == "budget", (d3, e3[-1200:])
    ev = [json.loads(x)["kind"] for x in (tmp_path / "cleared" / "events.jsonl").read_text().splitlines()]
    assert "armed" in ev and "stop_all" in ev
    assert arm_commands(tmp_path / "cleared" / "run.tlog")[0].param2 == 21196
    assert stop_acks(tmp_path / "cleared" / "run.tlog")
    assert "budget of 8 s used up" in e3

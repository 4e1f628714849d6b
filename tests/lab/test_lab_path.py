"""The lab path in CI: `tailbot run` (wall clock, camera stream, TCP links) against `tailbot sim serve`.

Why: `tailbot run` is the code that meets real cars; here it runs unchanged against simulated cars
and a simulated IP camera, so its guards and stop path are proved where the HIL proves the firmware.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from groundstation.scenario import load_scenario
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


# The two-car lab path (withdrawn in 1d382dc "under the CI suite's load", back since issue 30: what
# stalled it was a deadlock, not load). Its budgets come from pytest's 600 s: sim serve's start (<= 60 s,
# the fixture's own limit) and tailbot run's start and records (<= 30 s) leave the run 510 s; alone on a
# quiet machine it takes 110-130 s, and a run under load must be slower, never stalled.
PAIR_TIMEOUT = 600
PAIR_BUDGET = PAIR_TIMEOUT - 60 - 30


@pytest.mark.timeout(PAIR_TIMEOUT)
def test_two_cars_dock_tow_split_and_deliver_on_the_lab_path(tmp_path: Path, micropython: str) -> None:
    """Two cars on two TCP links dock, tow the three-object cluster, split and each deliver one more
    object, all through `tailbot run`; both cars report pair roles; the GCS heartbeat never pauses long
    enough for the cars' 1 s failsafe; `sim serve` reports its real-time factor."""
    from groundstation.fleet.records import read_events
    from groundstation.fleet.tlog import heartbeat_gaps, read_tlog

    srv = Server("paper_split", "--status-every", "5")
    try:
        rc, doc, err = run_lab(srv, "paper_split", tmp_path / "run", "--max-time", str(PAIR_BUDGET),
                               timeout=PAIR_BUDGET + 30)
    finally:
        src, serr = srv.stop()
    assert src == 0, serr[-600:]
    assert "real-time factor" in serr, serr[-600:]
    assert rc == 0 and doc["success"], (doc, err[-2500:], serr[-1000:])
    assert {"dock", "transfer", "split"} <= set(doc["primitives"]), doc["primitives"]
    radius = {g.id: g.radius for g in load_scenario("paper_split").goals}
    assert len(doc["goal_errors"]) == 5 and all(e <= max(radius.values()) for e in doc["goal_errors"].values()), doc
    msgs = read_tlog(tmp_path / "run" / "run.tlog")
    roles: dict[int, set[int]] = {}
    for _, m in msgs:
        if m.get_type() == "TAILBOT_DOCK_STATUS":
            roles.setdefault(m.get_srcSystem(), set()).add(m.role)
    assert roles[1] & {1, 2, 3} and roles[2] & {1, 2, 3}, roles      # both cars reported a pair role
    gaps = heartbeat_gaps(msgs)
    assert set(gaps) == {"0", "1"} and all(g["max_gap_s"] <= 0.5 for g in gaps.values()), gaps
    events = read_events(tmp_path / "run" / "events.jsonl")
    texts = [e.get("text", "") for e in events if e["kind"] == "statustext"]
    assert not [t for t in texts if "no GCS heartbeat" in t], texts   # the cars' GCS failsafe never fired
    # a group is one dispatch: every group key is unique to its attempt
    keys = {e["group"] for e in events if e["kind"] == "dispatch" and e.get("group")}
    assert keys and all("#" in k for k in keys), keys

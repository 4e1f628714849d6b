"""U0 (fine drag) alone brings the object to the goal in the HIL: the primitive moves the object about
as the pulley model predicts (before the session-3 recipe it pushed the object away, 3.9 m from goal)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

from groundstation.scenario import load_scenario


def test_u0_only_plan_reaches_the_goal(tmp_path):
    from hil.simrun import SimOptions, run_scenario

    base = load_scenario("paper_fig3_9")
    sc = replace(base, planner=replace(base.planner, primitives=("U0",)))
    res = run_scenario(sc, SimOptions(seed=1, out=str(tmp_path / "run"), camera=False, max_time=400.0,
                                      progress=False))
    assert res["success"], res["reason"]
    # every fine drag moved the object forward along its push direction, more than sideways (in the
    # loop it overshoots: 1.5x the planned d at the median, calibration/README.md "U0 in the loop")
    ev = [json.loads(line) for line in (Path(res["out_dir"]) / "events.jsonl").read_text().splitlines()]
    steps = [e for e in ev if e["kind"] == "dispatch" and e.get("primitive") == "U0"]
    assert 4 <= len(steps) <= 12
    sides = []
    for a, b in zip(steps, steps[1:], strict=False):
        (x0, y0), (px, py), (x1, y1) = a["object_before"][:2], a["predicted"][:2], b["object_before"][:2]
        planned = math.hypot(px - x0, py - y0)
        along = ((x1 - x0) * (px - x0) + (y1 - y0) * (py - y0)) / planned
        sides.append(abs((x1 - x0) * (y0 - py) + (y1 - y0) * (px - x0)) / planned)
        assert 0.5 * planned < along < 3.5 * planned, (planned, along)
    assert sorted(sides)[len(sides) // 2] < 0.25

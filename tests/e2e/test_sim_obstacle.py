"""Single-object task with a static obstacle between object and goal (hil/scenarios/paper_obstacle.toml,
safety preference of Path-2, Figure 3.15): the run completes and the object never touches the obstacle."""

from __future__ import annotations

import numpy as np

from groundstation.fleet.records import read_events
from groundstation.report import tracks_from_events
from groundstation.scenario import load_scenario


def _clearance(track: np.ndarray, polygon, radius: float) -> float:
    """Smallest distance between the object's edge and the (convex, axis-aligned here) obstacle."""
    xs, ys = [p[0] for p in polygon], [p[1] for p in polygon]
    cx, cy = (min(xs) + max(xs)) / 2, (min(ys) + max(ys)) / 2
    hx, hy = (max(xs) - min(xs)) / 2, (max(ys) - min(ys)) / 2
    dx = np.maximum(np.abs(track[:, 0] - cx) - hx, 0.0)
    dy = np.maximum(np.abs(track[:, 1] - cy) - hy, 0.0)
    return float(np.hypot(dx, dy).min() - radius)


def test_obstacle_scenario_has_a_block_on_the_direct_line():
    sc = load_scenario("paper_obstacle")
    (ob,) = sc.arena.obstacles
    o, g = np.array(sc.objects[0].pose[:2]), np.array(sc.goals[0].position)
    line = o + np.linspace(0, 1, 200)[:, None] * (g - o)
    assert _clearance(line, ob.polygon, sc.objects[0].size) < 0.0       # the straight push would hit it
    assert sc.planner.preferences.safety >= 0.4          # Path-2 of Figure 3.15 (α sums to 1, §3.5.2.3)


def test_safest_plan_goes_round_the_obstacle_in_the_hil(tmp_path):
    from groundstation.planning import Planner
    from hil.simrun import SimOptions, run_scenario

    sc = load_scenario("paper_obstacle")
    # the budget from the plan the run will execute (same scenario, same seed): with hil.json's
    # semi-rigid strike (issue 28, session 12) the plan is 3 U2 then drags, 149 s predicted (the 1.5 m/s
    # strike fitted nowhere near the block: 10 U0 + U1, 396 s); 2x covers the replans
    predicted = Planner(sc).plan().costs.time
    res = run_scenario(sc, SimOptions(out=str(tmp_path / "run"), camera=False, max_time=2.0 * predicted + 60.0,
                                      progress=False))
    assert res["success"], res["reason"]
    track = tracks_from_events(read_events(tmp_path / "run" / "events.jsonl"))["o1"]
    assert len(track) > 100
    # the object keeps clear of the block (0.219 m at this seed with hil.json, whose path_waypoint
    # knows that strikes curve ~0.2 m off their chord; calibration/README.md "Strike repeatability")
    assert sc.planner.model == "hil"
    assert _clearance(track, sc.arena.obstacles[0].polygon, sc.objects[0].size) > 0.05

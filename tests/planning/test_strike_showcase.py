"""The strike's showcase scenarios (Kim 2017 §3.7.3, Figures 3.21-3.23) load, validate and plan with the
default planner: through a gap the car cannot pass, away from a wall, out of a corner."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.cli import main
from groundstation.planning import Planner
from groundstation.planning.motion import trace
from groundstation.scenario import builtin_scenarios, load_scenario

SHOWCASE = ("paper_passage", "paper_stuck_wall", "paper_stuck_corner")
WALL_X = (0.50, 0.54)           # paper_passage's wall, with the gap y 0.35 .. 0.65
BODY = 0.12                     # the planner's car disc (model robot.body_radius)


@pytest.mark.parametrize("name", SHOWCASE)
def test_shipped_and_valid(name, capsys):
    assert name in builtin_scenarios()
    assert main(["scenarios", name]) == 0
    assert "valid" in capsys.readouterr().out


@pytest.fixture(scope="module")
def passage():
    planner = Planner(load_scenario("paper_passage"))
    return planner, planner.plan()


def _car_points(plan):
    """Every position the car is planned to drive through (u- Dubins paths and the primitives' segments)."""
    pose = plan.robot_start
    pts = []
    for st in plan.steps:
        for segs in (st.navigation, st.motion.segments):
            for _, p in trace(pose, segs):
                pts.append(p)
            if segs:
                pose = st.robot_approach_pose if segs is st.navigation else st.robot_end_pose
    return np.concatenate(pts)


def test_the_passage_is_one_strike_through_the_gap_the_car_never_enters(passage):
    planner, plan = passage
    assert 1 <= len(plan.steps) <= 4
    last = plan.steps[-1]
    assert last.name == "U2"
    assert last.object_before[0] < WALL_X[0] and last.object_after[0] > WALL_X[1]     # its centre past the wall
    assert 0.35 < last.object_after[1] < 0.65 or abs(last.object_after[1] - 0.5) < 0.3
    assert math.dist(plan.predicted_final[:2], plan.goal.position) <= plan.goal.radius
    # the car stays where it fits: its planned path never reaches the wall's line, so never enters the
    # gap (TreeConfig.gap_margin: a passage narrower than the car + 0.10 m a side is refused) ...
    car = _car_points(plan)
    assert car[:, 0].max() < WALL_X[0] - BODY
    # ... and no pose in the whole tree has its centre in the gap or beyond it (a car may stop with its
    # nose at the gap's mouth: the planner refuses no nominal path for coming close to one block, J3
    # prices that), while objects reach the far side
    t = planner.tree
    assert t.robot_end[: t.n, 0].max() < WALL_X[0]
    assert t.approach[: t.n, 0].max() < WALL_X[0]
    assert (t.state[: t.n, 0] > WALL_X[1] + 0.075).any()


def test_the_passage_strike_is_priced_for_its_chain_crossing_the_wall(passage):
    """The chain sweeps its whole 0.84 m circle before the hit (the car turns 470-550° at speed first,
    bench/strike_probe.py); every strike through the 0.30 m gap has that circle cross the wall, which the
    tree's 12 circle points (0.44 m apart) did not see (J3 of the strike was 0.08). The plan says so now."""
    _, plan = passage
    last = plan.steps[-1]
    assert last.cost_safety == pytest.approx(1.0)
    assert plan.costs.safety >= 1.0


def test_the_stuck_object_is_whipped_off_the_wall():
    plan = Planner(load_scenario("paper_stuck_wall")).plan()
    first = plan.steps[0]
    assert first.name == "U2"                      # no drag, hook or snare fits 1.5 cm from the wall
    assert first.object_after[1] < first.object_before[1] - 0.05
    assert math.dist(plan.predicted_final[:2], plan.goal.position) <= plan.goal.radius


def test_the_cornered_object_is_struck_out_along_the_wall():
    """The aimed strike (strike_aim 30°) lays its lock circle towards the arena's middle and throws the
    object down the right wall (or into it, where it slides: walls.py), out of the corner."""
    sc = load_scenario("paper_stuck_corner")
    plan = Planner(sc).plan()
    first = plan.steps[0]
    assert first.name == "U2"
    assert 255 <= math.degrees(first.phi) <= 315           # the lock circle towards the arena's middle
    hx = sc.arena.size[0] / 2
    assert first.object_after[0] <= hx - 0.075 + 1e-9                              # not into the right wall
    assert first.object_after[1] < first.object_before[1] - 0.3                   # down it, out of the corner
    assert math.dist(plan.predicted_final[:2], plan.goal.position) <= plan.goal.radius


def test_the_showcase_study_file_covers_the_three_scenarios():
    from hil.study.spec import load_study

    s = load_study("strike_showcase")
    assert s.kind == "sim" and s.trials == 10 and s.camera
    assert [c.scenario for c in s.cells] == list(SHOWCASE)


def test_a_re_aimed_step_whose_car_does_not_fit_is_not_clear():
    """Corner run 2's re-aimed strike (then 250° from (2.515, 1.449); with the aimed 0.84 m reach, 225°):
    its approach pose is beyond the top wall; the planner's re-aim check refuses it (and grows a fresh
    tree) instead of sending it."""
    from dataclasses import replace

    planner = Planner(load_scenario("paper_stuck_corner"))
    plan = planner.plan()
    assert planner._clear(plan.steps[0])
    bad = replace(plan.steps[0], phi=math.radians(225), object_before=(2.515, 1.449, 0.0),
                  object_after=(1.92, 0.92, 0.0))
    assert not planner._clear(bad)

"""Plan-level acceptance of the preference vector α (Kim 2017 §3.5.2.3, Figures 3.9 and 3.15).

Three RRT seeds per scenario, medians over seeds: the dissertation's own α values must select the
dissertation's regimes with one cost (search.TIME_SCALE, SAFETY_SCALE; docs/goal-formulas.md
"Units of J1, J2, J3"). Figure 3.15 uses paper_obstacle's layout with the dissertation's model
(paper.json): the regimes are the dissertation's claim about its model; the HIL-fitted hil.json
that paper_obstacle names for execution makes U1 as slow per metre as U0 (docs/goal-formulas.md).
"""

from __future__ import annotations

import json
import statistics
from dataclasses import replace

import pytest

from groundstation.planning import Planner, Weights
from groundstation.planning.models import models_dir, parse_model
from groundstation.scenario import load_scenario, parse_scenario

SEEDS = (1, 2, 3)
NODES = 20000
# the obstacle's detours need a larger tree: at 20 000 nodes the median Path-2 has 9 primitives
# (seeds 1-3: 9, 6, 9), at 30 000 8 (8, 6, 9) and at 40 000 8 (8, 6, 9)
NODES_OBSTACLE = 30000


# Figure 3.15 with the dissertation's statistics and a compact strike layout: the lock circle 0.233 m
# at 0.44 m, 1.25 turns, not aimed (paper.json before issue 28). Why pinned: the HIL car's grip-limited
# strike (paper.json now: circle 0.287 m at 0.84 m, aimed 30°) sweeps its tail over a 1.68 m disc and
# starts 2.14 m to the side of the object, so in this 5.18 x 4.27 m layout no strike fits near the 0.5 m
# block and the planner (rightly) drags round it: seeds 1-3 at 30 000 nodes gave Path-1 = 12 x U1 (443 s)
# / 12 U1 + U0 (481 s) / 12 U1 + U0 (476 s), the same plan as Path-2 on seeds 2 and 3
# (docs/goal-formulas.md "Figure 3.15 and the strike's footprint"). These tests are about the cost:
# that the dissertation's α values select its regimes where its strike fits, as its lab's did.
COMPACT_STRIKE = {"strike_radius_cm": 23.3, "strike_reach_cm": 44.0, "strike_turns": 1.25, "strike_aim_deg": 0.0}


def _compact_strike_model():
    doc = json.loads((models_dir() / "paper.json").read_text())
    doc["primitives"]["U2"].update(COMPACT_STRIKE)
    return parse_model(doc, "paper.json (compact strike)")


def _alpha(time: float, safety: float) -> Weights:
    return Weights(time, 1.0 - time - safety, safety)


def _share(plan, name: str) -> float:
    return sum(s.name == name for s in plan.steps) / len(plan.steps)


def _plans(scenario, settings: dict[str, Weights], nodes: int = NODES, model=None) -> dict[str, list]:
    out: dict[str, list] = {k: [] for k in settings}
    for seed in SEEDS:
        planner = Planner(scenario, seed=seed, nodes=nodes, model=model)
        planner.plan()
        for k, w in settings.items():
            out[k].append(planner.search(w))
    return out


def _median(values) -> float:
    return statistics.median(values)


@pytest.fixture(scope="module")
def fig3_15():
    sc = load_scenario("paper_obstacle")
    sc = replace(sc, planner=replace(sc.planner, model="paper"))
    return _plans(sc, {"Path-1": _alpha(0.0003, 0.1), "Path-2": _alpha(0.0003, 0.4), "Path-3": _alpha(0.0001, 0.1)},
                  NODES_OBSTACLE, _compact_strike_model())


@pytest.fixture(scope="module")
def fig3_9():
    return _plans(load_scenario("paper_fig3_9"), {a: _alpha(a, 0.0) for a in (1e-5, 1e-4, 2e-4, 3e-4)})


def test_fig3_15_time_orders_the_paths(fig3_15):
    t = {k: _median(p.costs.time for p in v) for k, v in fig3_15.items()}
    assert t["Path-1"] < t["Path-2"] < t["Path-3"], t


def test_fig3_15_path1_is_the_riskiest(fig3_15):
    r = {k: _median(p.costs.safety for p in v) for k, v in fig3_15.items()}
    assert r["Path-1"] > r["Path-2"], r


def test_fig3_15_path3_drags_path1_and_path2_are_short(fig3_15):
    assert _median(_share(p, "U1") for p in fig3_15["Path-3"]) > 0.5, [[s.name for s in p.steps]
                                                                        for p in fig3_15["Path-3"]]
    for k in ("Path-1", "Path-2"):
        assert _median(len(p.steps) for p in fig3_15[k]) <= 8, k


def test_fig3_15_three_different_plans(fig3_15):
    different = 0
    for i in range(len(SEEDS)):
        plans = [tuple((s.name, round(s.phi, 6)) for s in fig3_15[k][i].steps) for k in fig3_15]
        different += len(set(plans)) == 3
    assert different >= 2, different


def test_fig3_9_regimes(fig3_9):
    assert _median(_share(p, "U0") for p in fig3_9[1e-5]) > 0.5
    assert _median(_share(p, "U1") for p in fig3_9[1e-4]) > 0.5
    assert _median(_share(p, "U2") for p in fig3_9[3e-4]) > 0.5
    assert _median(sum(s.name == "U2" for s in p.steps) for p in fig3_9[3e-4]) <= 5
    mixes = [_share(p, "U1") > 0 and _share(p, "U2") > 0 for p in fig3_9[2e-4]]
    assert sum(mixes) >= 2, [[s.name for s in p.steps] for p in fig3_9[2e-4]]
    times = [_median(p.costs.time for p in fig3_9[a]) for a in (1e-5, 1e-4, 2e-4, 3e-4)]
    assert times == sorted(times, reverse=True), times


# A wall across the way (not a shipped scenario): from the bottom fence up to y = 1.4, leaving a
# 0.73 m gap at the top; the object must go round its end, close to the wall or wide of it.
WALL = """
schema = 1
name = "wall"
seed = 1
[arena]
size = [5.18, 4.27]
obstacles = [ { polygon = [[-0.05, -2.135], [0.05, -2.135], [0.05, 1.40], [-0.05, 1.40]] } ]
[[robots]]
id = "r1"
pose = [-1.60, 1.00, 0.0]
[[objects]]
id = "o1"
pose = [-1.00, 1.00, 0.0]
[[goals]]
id = "g1"
position = [1.00, -1.00]
heading = 3.14159
radius = 0.30
[task]
kind = "single"
[planner]
preferences = { time = 0.0003, safety = 0.1 }
model = "paper"
"""


def test_raising_the_safety_weight_never_raises_the_risk():
    sc = parse_scenario(WALL)
    for seed in SEEDS[:2]:
        planner = Planner(sc, seed=seed, nodes=10000, model=_compact_strike_model())   # see COMPACT_STRIKE
        planner.plan()
        risk = [planner.search(_alpha(0.0003, a3)).costs.safety for a3 in (0.0, 0.05, 0.1, 0.2, 0.4, 0.8)]
        assert all(b <= a + 1e-9 for a, b in zip(risk, risk[1:], strict=False)), (seed, risk)
        assert risk[-1] < risk[0], (seed, risk)     # the layout does offer safer plans (seeds 1, 2: 2.8 -> 2.3, 3.1 -> 2.1)


def test_plan_json_and_steps_carry_the_risk(fig3_15):
    plan = fig3_15["Path-1"][0]
    d = plan.to_json()
    steps = d["primitives"]
    assert all(0.0 <= s["risk"] <= 1.0 for s in steps)
    assert sum(s["risk"] for s in steps) == pytest.approx(d["costs"]["safety"], abs=1e-9)

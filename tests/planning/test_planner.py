"""Particle RRT + search: the preference (Fig 3.9) and obstacle (Fig 3.15) experiments, execution API."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from groundstation.planning import Planner, Weights, plan_single
from groundstation.planning.models import models_dir, parse_model
from groundstation.planning.motion import trace
from groundstation.planning.search import SAFETY_SCALE
from groundstation.scenario import load_scenario, parse_scenario

# alpha_time (J1 in 1/60 s, see search.TIME_SCALE), swept from conservative to optimistic around the
# dissertation's four (1e-5, 1e-4, 2e-4, 3e-4; tests/planning/test_preference_regimes.py checks those).
ALPHAS = tuple(np.geomspace(1e-6, 1e-2, 25))

# The dissertation's statistics and timings from the shipped model, with the executor geometry pinned,
# so that tuning the geometry to the HIL physics does not move these experiments' regimes.
PINNED_GEOMETRY = {
    "U0": {"wrap_radius_cm": 25.0, "wind_turns": 1.0, "reverse_cm": 25.0, "lead_in_cm": 60.0, "pull_offset_cm": 25.0},
    "U1": {"wrap_radius_cm": 25.0, "wind_turns": 1.0, "min_drag_cm": 60.0, "lead_in_cm": 60.0},
    "U2": {"strike_radius_cm": 23.3, "strike_reach_cm": 63.3, "strike_turns": 1.5, "strike_lead_in_cm": 0.0,
           "strike_aim_deg": 0.0},
}


def _pinned_model():
    doc = json.loads((models_dir() / "paper.json").read_text())
    for name, keys in PINNED_GEOMETRY.items():
        doc["primitives"][name].update(keys)
    return parse_model(doc, "paper.json (pinned geometry)")


MODEL = _pinned_model()

# a U1 + U2 mix (Figure 3.9's 2e-4 band; the old 1.5e-5 per ms of J1 is 2.5e-4 per 1/60 s): plans whose
# strikes scatter the object, so adjusting and replanning have something to correct
MIX = Weights(2.5e-4, 1.0 - 2.5e-4, 0.0)

OBSTACLE = """
schema = 1
name = "obstacle"
seed = 3
[arena]
size = [5.18, 4.27]
obstacles = [ { polygon = [[-0.35, -0.35], [0.35, -0.35], [0.35, 0.35], [-0.35, 0.35]] } ]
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
preferences = { time = 0.0003, safety = 0.0 }
"""


@pytest.fixture(scope="module")
def fig39():
    # one fixed tree (no path simplifier, which adds nodes per search): the sweep's monotonic
    # properties are then exact properties of the argmin over one candidate set
    planner = Planner(load_scenario("paper_fig3_9"), seed=1, nodes=50000, particles=50, model=MODEL, simplify=False)
    planner.plan()
    return planner, [planner.search(Weights(a, 1.0 - a, 0.0)) for a in ALPHAS]


def _share(plan, name):
    return sum(s.name == name for s in plan.steps) / len(plan.steps)


def test_preferences_move_from_fine_drags_to_strikes(fig39):
    _, plans = fig39
    u2 = [_share(p, "U2") for p in plans]
    times = [p.costs.time for p in plans]
    acc = [p.costs.accuracy for p in plans]
    assert all(a <= b + 1e-12 for a, b in zip(u2, u2[1:], strict=False)), u2
    assert all(a >= b - 1e-9 for a, b in zip(times, times[1:], strict=False)), times
    assert all(a <= b + 1e-9 for a, b in zip(acc, acc[1:], strict=False)), acc
    # the regimes appear in order: U0-only (mostly), [U1-only], mixes, U2-only. With this pinned geometry
    # (a full wrap before every drag) U1 costs as much time per metre as U0 once the tree holds straight
    # U0 runs, so no U1-only band appears; the shipped model's four regimes at the dissertation's own
    # alpha values are tests/planning/test_preference_regimes.py::test_fig3_9_regimes
    u0_only = [i for i, p in enumerate(plans) if _share(p, "U0") >= 0.9 and len(p.steps) >= 12]
    u1_only = [i for i, p in enumerate(plans)
               if _share(p, "U1") >= 0.75 and _share(p, "U2") == 0 and 8 <= len(p.steps) <= 16]
    mixed = [i for i, p in enumerate(plans) if 0 < _share(p, "U2") < 1]
    u2_only = [i for i, p in enumerate(plans) if _share(p, "U2") == 1.0 and len(p.steps) <= 6]
    assert u0_only and mixed and u2_only, [[s.name for s in p.steps] for p in plans]
    assert u0_only[0] == 0 and u2_only[-1] == len(plans) - 1
    order = u0_only + u1_only + mixed + u2_only
    assert order == sorted(order), (u0_only, u1_only, mixed, u2_only)
    assert times[0] > 5 * times[-1]
    for p in plans:
        fx, fy, _ = p.predicted_final
        assert math.hypot(fx - 1.0, fy + 1.0) <= 0.30


def test_plan_steps_chain_up(fig39):
    _, plans = fig39
    for plan in plans:
        prev = plan.start
        robot = plan.robot_start
        for s in plan.steps:
            assert s.object_before == prev
            assert s.navigation, "u- must start with a Dubins path"
            # the u- pieces lead from the previous rest pose to the approach pose
            end = trace(robot, s.navigation)[-1][1][-1]
            # (within the 1e-4 m grid of the wire segments the planner emits)
            assert math.hypot(end[0] - s.robot_approach_pose[0], end[1] - s.robot_approach_pose[1]) < 2e-4
            assert s.duration > 0
            prev, robot = s.object_after, s.robot_end_pose
        assert plan.steps[-1].object_after == plan.predicted_final
        d = plan.to_json()
        json.dumps(d)
        assert {"primitives", "predicted_final", "costs", "tree_nodes", "planning_time_s"} <= set(d)
        assert {"time", "accuracy", "safety", "total"} <= set(d["costs"])


def test_obstacle_safety_weight_lowers_collision_probability():
    # Figure 3.15 has no clearance margins: the safety weight alone keeps the object off the block
    # (alpha_time and alpha_accuracy held, so the risk of the argmin over one fixed tree cannot rise)
    planner = Planner(parse_scenario(OBSTACLE), seed=3, nodes=30000, particles=50, model=MODEL, margins=(0.0, 0.0),
                      simplify=False)
    planner.plan()
    a3s = (0.0, 0.05, 0.1, 0.4, 1.0, 3.0)
    plans = [planner.search(Weights(3e-4, 0.6, a3)) for a3 in a3s]
    risk = [p.costs.safety for p in plans]
    # safety costs the rest of the objective (time and accuracy together: the weighted-sum optimum only
    # guarantees that; time alone may drop when accuracy pays for it, as with the issue-28 strike recipe)
    rest = [p.costs.total - a3 * SAFETY_SCALE * p.costs.safety for p, a3 in zip(plans, a3s, strict=True)]
    assert all(a >= b - 1e-12 for a, b in zip(risk, risk[1:], strict=False)), risk
    assert all(a <= b + 1e-9 for a, b in zip(rest, rest[1:], strict=False)), rest
    assert risk[0] > 0.05 and risk[-1] < 0.5 * risk[0], risk
    risky, safe = plans[0], plans[-1]
    # no nominal object transition crosses the obstacle, whatever the weights
    for plan in (risky, safe):
        for s in plan.steps:
            for t in np.linspace(0, 1, 50):
                x = s.object_before[0] + t * (s.object_after[0] - s.object_before[0])
                y = s.object_before[1] + t * (s.object_after[1] - s.object_before[1])
                assert max(abs(x), abs(y)) > 0.35 + 0.075 - 1e-9


def _simulate(planner, plan, rng, noise=True):
    """Execute with the model's own noise: object moves by a sampled displacement of each step."""
    obj = np.array(plan.start)
    robot = np.array(plan.robot_start)
    n = 0
    while (step := planner.next_step(tuple(obj), tuple(robot))) is not None and n < 60:
        n += 1
        prim = planner.model.primitive(step.name)
        sense = -1 if step.rotation == "cw" else 1
        d = prim.sample(rng, np.array([step.param]), 1, sense)[0, 0] if noise else \
            prim.nominal(np.array([step.param]), sense)[0]
        c, s = math.cos(step.phi), math.sin(step.phi)
        obj = obj + np.array([c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]])
        robot = np.array(step.robot_end_pose)
    return obj, n


def test_variants_execute_and_replanning_reaches_goal():
    sc = load_scenario("paper_fig3_9")
    errs = {}
    for variant in ("simple", "adjustable", "adjustable+replanning"):
        e = []
        planner = Planner(sc, seed=5, nodes=8000, particles=30, variant=variant, weights=MIX)
        plan = planner.plan()
        for trial in range(4):
            planner.reset()
            obj, n = _simulate(planner, plan, np.random.default_rng(100 + trial))
            assert n >= len(plan.steps) if variant != "adjustable+replanning" else n >= 1
            e.append(math.hypot(obj[0] - 1.0, obj[1] + 1.0))
        errs[variant] = float(np.mean(e))
    assert errs["adjustable+replanning"] <= 0.30
    assert errs["adjustable+replanning"] <= errs["simple"] + 1e-9


def test_next_step_re_aims_phi_from_observed_state():
    sc = load_scenario("paper_fig3_9")
    planner = Planner(sc, seed=2, nodes=4000, particles=20, variant="adjustable")
    plan = planner.plan()
    first = plan.steps[0]
    shifted = (first.object_before[0] + 0.05, first.object_before[1] - 0.04, first.object_before[2])
    step = planner.next_step(shifted, plan.robot_start)
    assert step.name == first.name and step.object_before == shifted
    # the re-aimed primitive's mean displacement points at the planned next state
    assert math.hypot(step.object_after[0] - first.object_after[0], step.object_after[1] - first.object_after[1]) \
        < 0.08
    assert step.phi != pytest.approx(first.phi)
    simple = Planner(sc, seed=2, nodes=4000, particles=20, variant="simple")
    sp = simple.plan()
    s1 = simple.next_step(shifted, sp.robot_start)
    assert s1.phi == pytest.approx(sp.steps[0].phi)


def test_extended_portfolio_plans():
    sc = load_scenario("paper_fig3_9")
    plan = plan_single(sc, seed=4, nodes=6000, particles=20,
                       primitives=("U1", "HOOK_TOW", "SNARE_DRAG", "HOOK_STRIKE"), senses=(-1, 1))
    kinds = {s.motion.motion for s in plan.steps}
    assert kinds <= {"drag", "hook_tow", "snare_drag", "hook_strike"}
    for s in plan.steps:
        names = [g.kind for g in s.motion.segments]
        if s.motion.motion == "hook_tow":
            assert names[:2] == ["HOOK", "WIND"] and "UNWIND" in names
        if s.motion.motion == "hook_strike":
            assert "STRIKE" in names and "WIND" in names


def test_replanning_reuses_the_tree_near_a_node_and_regrows_elsewhere():
    sc = load_scenario("paper_fig3_9")
    planner = Planner(sc, seed=7, nodes=6000, particles=20, variant="adjustable+replanning",
                      weights=MIX)
    plan = planner.plan()
    tree = planner.tree
    # an observed state that is off plan but sits on an existing tree node whose subtree reaches the goal
    from groundstation.planning.search import in_goal

    on_plan = {tuple(s.object_after) for s in plan.steps}
    node = None
    for g in np.flatnonzero(in_goal(tree.state[: tree.n], planner.s.goal)):
        chain = [int(g)]
        while tree.parent[chain[-1]] > 0:
            chain.append(int(tree.parent[chain[-1]]))
        off = [i for i in chain if tuple(tree.state[i]) not in on_plan]
        if off and tuple(tree.state[chain[-1]]) not in on_plan and \
                math.dist(tree.state[chain[-1], :2], plan.start[:2]) > 0.15:
            node = chain[-1]
            break
    assert node is not None
    obs = tuple(float(v) for v in tree.state[node])
    step = planner.next_step(obs, plan.robot_start)
    assert planner.replans == 1 and planner.tree is tree
    assert step is not None and step.object_before == obs
    # far from every node (beyond reuse_radius): a fresh tree is grown from the observed state
    planner.reset()
    d = np.hypot(tree.state[: tree.n, 0] - 2.2, tree.state[: tree.n, 1] - 1.8)
    if d.min() > planner.reuse_radius:
        step = planner.next_step((2.2, 1.8, 0.0), plan.robot_start)
        assert planner.replans == 1 and planner.tree is not tree and planner.tree.state[0, 0] == 2.2


def test_replanning_from_the_same_spot_grows_a_fresh_tree():
    """A first step that did nothing (object where the last replan started) must not be handed out again."""
    planner = Planner(load_scenario("paper_fig3_9"), seed=2, nodes=3000, particles=10, model=MODEL)
    plan = planner.plan()
    obs = np.array(plan.start) + np.array([0.3, -0.2, 0.0])
    robot = np.array(plan.robot_start)
    planner._replan(obs, robot)
    first_tree, first = planner.tree, planner.current.steps[0]
    planner._replan(obs + np.array([0.005, 0.0, 0.0]), robot)        # "stuck": within 2 cm
    assert planner.tree is not first_tree
    assert planner.current.steps[0].object_before != first.object_before or \
        planner.current.steps[0].phi != first.phi


def test_an_exhausted_plan_short_of_the_goal_is_replanned_not_ended(monkeypatch):
    """tailbot sim seed 13 (hil.json) ended 0.311 m from the goal with "the plan is exhausted": the reused
    subtree's best node was its own anchor (stay put), giving an empty plan. A fresh tree is grown instead."""
    import groundstation.planning.planner as P

    planner = Planner(load_scenario("paper_fig3_9"), seed=3, nodes=3000, particles=10, model=MODEL)
    plan = planner.plan()
    tree = planner.tree
    node = next(i for i in range(1, tree.n) if math.dist(tree.state[i, :2], planner.s.goal.position) > 0.5)
    obs = tuple(float(v) for v in tree.state[node])        # on a tree node: the subtree is searched first
    real = P.search

    def anchor_only(t, goal, weights, root=0, allowed=None):
        if root:                                            # the reused subtree says "stay here"
            return P.SearchResult(root, (root,), 0.0, 1.0, 0.0, 1.0, 0.0, 1)
        return real(t, goal, weights, root=root, allowed=allowed)

    monkeypatch.setattr(P, "search", anchor_only)
    planner._k = len(plan.steps)                            # every step handed out
    step = planner.next_step(obs, plan.robot_start)
    assert step is not None and planner.tree is not tree and planner.tree.state[0, 0] == obs[0]
    assert step.object_before == obs


def test_a_re_aimed_step_that_would_cross_the_obstacle_is_replanned():
    from dataclasses import replace

    planner = Planner(parse_scenario(OBSTACLE), seed=3, nodes=4000, particles=10, model=MODEL)
    planner.s = replace(planner.s, replan_threshold=100.0)     # only the re-aim check may replan
    plan = planner.plan()
    ax, ay = plan.steps[0].object_after[:2]
    # observe the object on the far side of the block from the planned next state
    d = math.hypot(ax, ay)
    obs = (-ax / d * 0.9, -ay / d * 0.9, 0.0)
    ws = planner.s.ws
    assert not ws.segments_free(np.array([obs[:2]]), np.array([[ax, ay]]), 0.075)[0]
    before = planner.replans
    step = planner.next_step(obs, plan.robot_start)
    assert step is not None and planner.replans > before
    a, b = np.array([step.object_before[:2]]), np.array([step.object_after[:2]])
    assert ws.segments_free(a, b, *ws.departure_margins(a, 0.075, 0.05))[0]

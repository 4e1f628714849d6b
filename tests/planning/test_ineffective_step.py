"""A primitive that moved the object less than its model predicts is not sent again unchanged (issue 32).

paper_stuck_corner under the `lab` HIL: the object did not move for 27 strikes while the replanning planner
handed out the same strike (φ 4.53-4.58 rad); the model says it carries the object 0.8 m, the chain never
reached it. `Planner.judge` compares the outcome with the model (2 σ of the primitive along the predicted
displacement) and the next step from there changes φ, sense or primitive; the executive logs it as
`primitive_ineffective`.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from groundstation.planning import Planner
from groundstation.planning.planner import AVOID_SIGMAS, same_step_tolerance, shortfall
from groundstation.scenario import load_scenario


def _same(a, b, tol) -> bool:
    return a.name == b.name and a.rotation == b.rotation and abs((a.phi - b.phi + math.pi) % (2 * math.pi) - math.pi) < tol


@pytest.fixture(scope="module")
def corner():
    planner = Planner(load_scenario("paper_stuck_corner"), nodes=4000, particles=20, seed=1)
    plan = planner.plan()
    return planner, plan


def test_the_threshold_is_the_primitives_sigma_along_the_prediction(corner):
    planner, plan = corner
    step = planner.next_step(plan.start, plan.robot_start)
    r = shortfall(planner.model, step, step.object_before)
    prim = planner.model.primitive(step.name)
    assert r["predicted"] == pytest.approx(math.dist(step.object_after[:2], step.object_before[:2]))
    # U2's along-track σ (paper.json: 122 cm² along x) is the one that counts for a strike along its mean
    assert 0.9 * math.sqrt(prim.cov[0, 0]) < r["sigma"] <= math.sqrt(prim.cov[0, 0] + prim.cov[1, 1])
    b = np.asarray(step.object_before[:2])
    u = (np.asarray(step.object_after[:2]) - b) / r["predicted"]
    just_in = b + u * (r["predicted"] - (AVOID_SIGMAS - 0.1) * r["sigma"])
    just_out = b + u * (r["predicted"] - (AVOID_SIGMAS + 0.1) * r["sigma"])
    fresh = Planner(load_scenario("paper_stuck_corner"), nodes=2000, particles=10, seed=1)
    assert fresh.judge(step, (*just_in, 0.0)) is None                 # within the model's own spread
    assert fresh.judge(step, (*just_out, 0.0)) is not None            # short by more than 2 σ
    # "the same step": 2 lateral σ over the travel (U2: 2 x 2.64 cm / 0.80 m, about 3.8°)
    radius, dphi = same_step_tolerance(prim, -1 if step.rotation == "cw" else 1, step.param)
    lat = math.sqrt(prim.cov[1, 1])
    assert dphi == pytest.approx(AVOID_SIGMAS * lat / math.hypot(*prim.mean[:2]), rel=0.15)
    assert radius == pytest.approx(max(AVOID_SIGMAS * lat, 0.02), rel=0.15)


def test_a_strike_that_moved_nothing_is_not_sent_again_unchanged():
    """The corner's first strike is observed not to have moved the object: every next step from there
    (three times over, as in the HIL) differs from each one that failed, in φ beyond the same-step window,
    in sense or in primitive; a step that moved as predicted is not flagged."""
    planner = Planner(load_scenario("paper_stuck_corner"), nodes=4000, particles=20, seed=1)
    plan = planner.plan()
    start = plan.start
    step = planner.next_step(start, plan.robot_start)
    assert planner.judge(step, step.object_after) is None            # it did what the model says
    failed = []
    for _ in range(3):
        verdict = planner.judge(step, start)                         # ... and now it moved nothing
        assert verdict is not None and verdict["moved"] == 0.0 and verdict["short"] > AVOID_SIGMAS * verdict["sigma"]
        failed.append(step)
        step = planner.next_step(start, step.robot_end_pose)
        assert step is not None and step.object_before == pytest.approx(start)
        for f in failed:
            assert not _same(step, f, verdict["dphi"]), (step.name, step.rotation, step.phi, f.phi)


def test_the_executive_reports_an_ineffective_primitive_and_tells_the_planner():
    from groundstation.executive import SingleObjectExecutive

    sc = load_scenario("paper_stuck_corner")
    judged = []

    def judge(step, observed):
        judged.append((step.name, tuple(observed)))
        return {"predicted": 0.8, "moved": 0.0, "along": 0.0, "short": 0.8, "sigma": 0.11}

    planner = SimpleNamespace(judge=judge, next_step=lambda obj, car: None, replans=0)
    session = SimpleNamespace(faults=[], lost=False)
    fleet = SimpleNamespace(links={"r1": SimpleNamespace(session=session)}, assign=lambda *a, **k: None)
    events = []
    ex = SingleObjectExecutive(sc, fleet, planner, event=lambda t, kind, **d: events.append((kind, d)))
    ex.state = "idle"
    ex._to_judge = SimpleNamespace(name="U2", phi=4.69, rotation="cw", object_before=(2.5, 2.04, 0.0),
                                   object_after=(2.43, 1.24, 1.77))
    ex.update(30.0, {"o1": (2.5, 2.04, 0.0), "r1": (1.8, 1.5, 0.0)}, {"o1": True})
    assert judged == [("U2", (2.5, 2.04, 0.0))]
    (kind, d), *_ = [e for e in events if e[0] == "primitive_ineffective"]
    assert d["primitive"] == "U2" and d["moved"] == 0.0 and ex.out.ineffective == 1
    assert ex._to_judge is None                                       # judged once

"""Simulator fidelity: the planner-compiled U1/U2, run by the firmware executor on the physics,
move the object like the dissertation's models (x within 20 %, rotation within 0.5 rad)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calibration.runner import WorldExecutor, run_seed
from groundstation.planning.models import load_model
from groundstation.scenario import load_scenario
from hil.params import PhysicsParams


def _runs(prim: str, n: int = 4, **kw) -> np.ndarray:
    sc = load_scenario("paper_fig3_9")
    ex = WorldExecutor(prim, sc.robots[0], sc.objects[0], PhysicsParams(), **kw)
    recs = [ex(i, run_seed(1, i)) for i in range(n)]
    assert all(r.ok for r in recs), [r.reason for r in recs if not r.ok]
    return np.array([r.displacement for r in recs])


@pytest.mark.parametrize("prim", ["U1", "U2"])
def test_compiled_primitive_matches_dissertation_mean(prim):
    model_mean = load_model("paper").primitive(prim).mean          # m, m, rad (cw read as the planner does)
    d = _runs(prim)
    x = d[:, 0].mean() / 100.0
    assert abs(x - model_mean[0]) <= 0.2 * model_mean[0], (x, model_mean)
    th = math.atan2(np.sin(d[:, 2]).mean(), np.cos(d[:, 2]).mean())
    assert abs(math.remainder(th - model_mean[2], 2 * math.pi)) <= 0.5, (th, model_mean)


def test_strike_survives_stale_pose_fixes_with_pose_lag_compensation():
    """30 ms old fixes: the firmware's POSE_LAG keeps the strike circle where the planner put it."""
    d = _runs("U2", n=2, fix_delay=0.03)
    assert d[:, 0].mean() > 60.0 and abs(d[:, 1].mean()) < 15.0, d

"""Simulator fidelity: the planner-compiled U1/U2, run by the firmware executor on the physics,
move the object like the dissertation's models (x within 20 %, rotation within 0.5 rad)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from calibration.runner import run_seed
from groundstation.cli import main
from groundstation.planning.models import load_model
from groundstation.scenario import load_scenario
from hil.calibration_world import WorldExecutor
from hil.params import PhysicsParams

# The ideal world, named (PhysicsParams() is its field defaults; scenarios default to `lab`): these are 4-run
# mean checks of the executor against the models; under `lab` U2's σx is 18-24 cm (calibration/README.md), so a
# 4-run mean moves by ±10 cm of 80. The lab spread is measured by the loop calibration, not here.
IDEAL = PhysicsParams.from_table({"profile": "ideal"})


def _runs(prim: str, n: int = 4, **kw) -> np.ndarray:
    sc = load_scenario("paper_fig3_9")
    ex = WorldExecutor(prim, sc.robots[0], sc.objects[0], IDEAL, **kw)
    recs = [ex(i, run_seed(1, i)) for i in range(n)]
    assert all(r.ok for r in recs), [r.reason for r in recs if not r.ok]
    return np.array([r.displacement for r in recs])


def _rotation_gap(d: np.ndarray, model_mean: np.ndarray) -> float:
    th = math.atan2(np.sin(d[:, 2]).mean(), np.cos(d[:, 2]).mean())
    return abs(math.remainder(th - model_mean[2], 2 * math.pi))


@pytest.mark.parametrize("prim", ["U1", "U2"])
def test_compiled_primitive_matches_dissertation_mean(prim):
    model_mean = load_model("paper").primitive(prim).mean          # m, m, rad (cw read as the planner does)
    d = _runs(prim)
    x = d[:, 0].mean() / 100.0
    assert abs(x - model_mean[0]) <= 0.2 * model_mean[0], (x, model_mean)
    if prim == "U1":
        assert _rotation_gap(d, model_mean) <= 0.5, (d[:, 2], model_mean)


@pytest.mark.xfail(strict=True, reason="issue 28: since the strike circle is the one the tyres hold (the car no "
                   "longer spins into the object), the struck object turns 0.1-0.3 rad ccw, not the dissertation's "
                   "4.51 cw (1.77 ccw mod 2 pi); calibration/README.md 'Strike circle'. Remove the mark when fixed.")
def test_strike_rotation_matches_dissertation_modulo_a_turn():
    model_mean = load_model("paper").primitive("U2").mean
    assert _rotation_gap(_runs("U2"), model_mean) <= 0.5


def test_strike_survives_stale_pose_fixes_with_pose_lag_compensation():
    """30 ms old fixes: the firmware's POSE_LAG keeps the strike circle where the planner put it."""
    d = _runs("U2", n=2, fix_delay=0.03)
    assert d[:, 0].mean() > 60.0 and abs(d[:, 1].mean()) < 15.0, d


def _shape_runs(prim: str, shape: str, scenario: str = "paper_table3_1", n: int = 4) -> np.ndarray:
    sc = load_scenario(scenario)
    obj = replace(sc.objects[0], shape=shape, mass=0.023)
    ex = WorldExecutor(prim, sc.robots[0], obj, IDEAL)
    recs = [ex(i, run_seed(1, i)) for i in range(n)]
    assert all(r.ok for r in recs), [r.reason for r in recs if not r.ok]
    return np.array([r.displacement for r in recs])


def test_table_3_1_friction_identified_from_one_cell_predicts_the_other_shapes(capsys):
    """Fit the 23 g objects' floor μ on the U1 cylinder cell (x 38.8 cm); the shipped paper_table3_1
    scenario holds that value, and with it other cells of Table 3.1 come out within 20 %.

    Mass alone (the 30 g cylinder's μ_o 0.6655) leaves the 23 g drag far short of Table 3.1."""
    assert _shape_runs("U1", "cylinder", scenario="paper_fig3_9")[:, 0].mean() < 0.8 * 38.8
    code = main(["calibrate", "identify", "--primitive", "U1", "--param", "mu", "--target", "x=38.8",
                 "--range", "0.05", "0.6655", "--sim", "paper_fig3_9", "--mass", "23", "--runs", "4",
                 "--jobs", "1", "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert abs(res["achieved_mean"][0] - 38.8) < 0.2, res
    assert abs(res["value"] - load_scenario("paper_table3_1").objects[0].mu) < 0.02, res
    for prim, shape, paper_x in (("U1", "star", 44.4), ("U1", "triangle", 41.1)):
        x = _shape_runs(prim, shape)[:, 0].mean()
        assert abs(x / paper_x - 1) <= 0.2, (prim, shape, x, paper_x)


@pytest.mark.xfail(strict=True, reason="issue 28: the strike the tyres can hold throws the 23 g, mu 0.168 star "
                   "beyond the 4 m test arena (v0^2 / 2 mu g: 4x the 30 g cylinder's 80 cm); the U1-identified mu "
                   "does not fit Table 3.1's U2 cells (84-99 cm); calibration/README.md 'Strike circle'")
def test_table_3_1_strike_cell_predicted_by_the_identified_friction():
    x = _shape_runs("U2", "star")[:, 0].mean()
    assert abs(x / 99.1 - 1) <= 0.2, x

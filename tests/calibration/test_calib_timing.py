"""The model's primitive time measured from the loop (calibration/fit.py `_timing_extra`, calibration/README.md
"Primitive time"): duration = what a run took from dispatch to rest beyond the planner's geometric part."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.fit import RunRecord, fit_primitive
from groundstation.planning.models import parse_model


def _gauss_runs(n: int, motion_s: float, rng: np.random.Generator, geometric: bool = True) -> list[RunRecord]:
    out = []
    for i in range(n):
        geo = float(rng.uniform(3.0, 9.0))               # Dubins + wrap at nav speed: varies with the start
        extra = {"geometric_s": geo} if geometric else {}
        out.append(RunRecord(i, i, (24.0 + rng.normal(0, 2), 5.0 + rng.normal(0, 1), -5.0 + rng.normal(0, 0.2)),
                             duration_s=geo + motion_s + rng.normal(0, 0.3), extra=extra))
    return out


def test_gaussian_entry_gets_the_time_beyond_the_geometric_part():
    m = fit_primitive("U1", _gauss_runs(40, 6.5, np.random.default_rng(3))).model
    assert m.extra["motion_s"] == pytest.approx(6.5, abs=0.2)
    assert m.extra["init_s"] == 0.0 and m.extra["termination_s"] == 0.0
    assert m.extra["timing_residual_sd_s"] == pytest.approx(0.3, abs=0.1)
    # runs of an executor that does not record the geometric part keep the base file's timing
    assert "motion_s" not in fit_primitive("U1", _gauss_runs(10, 6.5, np.random.default_rng(3), False)).model.extra


def test_u0_time_is_a_line_in_the_pull():
    rng = np.random.default_rng(4)
    recs = []
    for i in range(30):
        d = (10.0, 20.0, 25.0)[i % 3]
        pull = 20.0 + 2 * d
        geo = float(rng.uniform(3.0, 9.0))
        recs.append(RunRecord(i, i, (0.87 * d, 0.0, -0.14 * d), duration_s=geo + 2.0 + pull / 100 / 0.3
                              + rng.normal(0, 0.1), extra={"d_cm": d, "geometric_s": geo, "pull_cm": pull}))
    m = fit_primitive("U0", recs).model
    assert m.extra["init_s"] == pytest.approx(2.0, abs=0.5) and m.extra["drag_rate"] == pytest.approx(0.3, rel=0.1)


def test_the_planner_reads_the_fitted_time_back():
    """Round trip: the fitted keys are the planner's `duration` (no double count of the wrap)."""
    import json

    from calibration.model_merge import primitive_to_dict

    fit = fit_primitive("U1", _gauss_runs(20, 6.5, np.random.default_rng(5))).model
    base = json.loads(open("calibration/models/paper.json").read())
    entry = {**base["primitives"]["U1"], **primitive_to_dict(fit)}
    model = parse_model({**base, "primitives": {"U1": entry}}, "<test>")
    assert model.primitive("U1").duration(np.zeros(1))[0] == pytest.approx(fit.extra["motion_s"])

"""Fitting recovers known means/covariances, counts rejected runs, handles rotation wrap-around."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.fit import RunRecord, circular_mean, fit_gaussian, fit_primitive
from groundstation.errors import BadInput

MEAN = np.array([26.9, 5.23, 4.899])
COV = np.array([[5.1673, 1.6611, 0.2215], [1.6611, 1.4337, 0.1414], [0.2215, 0.1414, 0.0183]])


def _records(n: int, seed: int = 0, mean=MEAN, cov=COV, sign: float = -1.0) -> list[RunRecord]:
    """Runs of a clockwise primitive: the executor records the continuous ccw-positive rotation."""
    rng = np.random.default_rng(seed)
    x = rng.multivariate_normal(mean, cov, size=n)
    x[:, 2] *= sign
    r = rng.multivariate_normal([0, 0, 0], np.diag([3, 0.1, 0.01]), size=n)
    return [RunRecord(i, 1000 + i, tuple(x[i]), tuple(r[i])) for i in range(n)]


def test_recovers_mean_and_cov_within_statistical_tolerance():
    n = 4000
    res = fit_primitive("U1", _records(n, seed=5))
    g = res.model.displacement
    se = np.sqrt(np.diag(COV) / n)
    assert np.all(np.abs(g.mean - MEAN) < 4 * se)
    # Var of a sample covariance entry: (s_ij^2 + s_ii s_jj) / (n-1)
    se_cov = np.sqrt((COV**2 + np.outer(np.diag(COV), np.diag(COV))) / (n - 1))
    assert np.all(np.abs(g.cov - COV) < 4 * se_cov)
    assert res.model.kind == "gaussian" and res.used == n and res.rejected == 0
    assert res.model.robot_end.cov[0, 0] == pytest.approx(3, rel=0.1)


def test_unbiased_covariance_exactly():
    x = np.array([[1.0, 2, 0.1], [2, 1, 0.3], [4, 0, 0.2]])
    g = fit_gaussian(x)
    assert np.allclose(g.cov, np.cov(x.T, ddof=1))
    assert g.samples == 3


def test_rejected_runs_are_counted_and_excluded():
    recs = _records(30, seed=1)
    bad = [RunRecord(100, 1, None, ok=False, reason="tracking failure"),
           RunRecord(101, 2, (1e6, 1e6, 0), ok=False, reason="tracking failure"),
           RunRecord(102, 3, (1e6, 0, 0), ok=False, reason="tag lost"),
           RunRecord(103, 4, None)]
    res = fit_primitive("U1", recs + bad)
    assert res.used == 30 and res.rejected == 4
    assert res.rejected_reasons == {"tracking failure": 2, "tag lost": 1, "no displacement measured": 1}
    assert res.model.extra["rejected_runs"] == 4
    clean = fit_primitive("U1", recs)
    assert np.allclose(res.model.displacement.mean, clean.model.displacement.mean)


def test_too_few_runs():
    with pytest.raises(BadInput, match="only 1 good run"):
        fit_primitive("U1", _records(1) + [RunRecord(5, 5, None, ok=False)])


def test_rotation_wraparound_straddling_zero():
    # a clockwise turn of ~0.05 rad either side of 0: in [0, 2pi) the raw values are 0.0x and 6.2x
    rng = np.random.default_rng(2)
    th = rng.normal(-0.02, 0.05, size=500)
    x = np.column_stack([rng.normal(size=500), rng.normal(size=500), th % (2 * np.pi)])
    g = fit_gaussian(x, angles="circular")
    assert g.mean[2] == pytest.approx((-0.02) % (2 * np.pi), abs=0.01)
    assert g.cov[2, 2] == pytest.approx(0.05**2, rel=0.2)      # not ~ (pi)^2
    raw = fit_gaussian(x)                                      # the default: unwrapped statistics
    assert raw.cov[2, 2] > 1.0                                 # the naive fit is torn apart


def test_file_theta_is_sense_times_continuous_rotation():
    # U1 turns the object clockwise by 4.899 rad (continuous, as the world reports it: -4.899)
    recs = _records(2000, seed=9)
    res = fit_primitive("U1", recs)
    g = res.model.displacement
    assert g.mean[2] == pytest.approx(4.899, abs=0.02)
    assert res.model.extra["rotation"] == "cw"
    # more than a turn stays more than a turn (Table 3.1: U1 6.6 rad)
    big = fit_primitive("U1", _records(500, seed=3, mean=np.array([41.1, -1.2, 6.6]))).model.displacement
    assert big.mean[2] == pytest.approx(6.6, abs=0.05)
    # a counter-clockwise primitive keeps the sign of the measurement
    ccw = fit_primitive("U1", _records(500, seed=4, sign=1.0), rotation="ccw").model.displacement
    assert ccw.mean[2] == pytest.approx(4.899, abs=0.05)
    with pytest.raises(BadInput, match="rotation sense"):
        fit_primitive("U1", recs, rotation="left")
    # circular statistics remain an explicit option (external data known modulo 2 pi)
    circ = fit_primitive("U1", _records(2000, seed=9, mean=np.array([26.9, 5.23, 4.899 + 2 * np.pi])),
                         angles="circular").model.displacement
    assert circ.mean[2] == pytest.approx(4.899, abs=0.02)
    assert circular_mean(np.array([6.0, 0.2])) == pytest.approx((6.0 + 0.2 + 2 * np.pi) / 2 % (2 * np.pi))


def test_u0_fits_l_min_and_variance():
    rng = np.random.default_rng(4)
    lm = rng.normal(20.0, 1.5, size=400)
    recs = [RunRecord(i, i, (10.0 + rng.normal(0, 0.2), rng.normal(0, 0.3), 2.6 + rng.normal(0, 0.01)),
                      l_min=float(lm[i]), extra={"predicted": [10.0, 0.0, 2.6]}) for i in range(400)]
    recs.append(RunRecord(400, 400, (1, 1, 1)))                 # no L_min measured -> rejected
    recs.append(RunRecord(401, 401, None, ok=False))
    res = fit_primitive("U0", recs)
    assert res.model.kind == "analytic"
    assert res.model.l_min == pytest.approx(lm.mean())
    assert res.model.l_min_var == pytest.approx(lm.var(ddof=1))
    assert res.model.l_min == pytest.approx(20.0, abs=4 * 1.5 / 20)
    assert res.rejected == 2 and res.used == 400
    assert np.sqrt(np.diag(res.model.noise.cov)) == pytest.approx([0.2, 0.3, 0.01], rel=0.15)
    assert res.model.displacement is None


def test_record_json_roundtrip():
    r = RunRecord(3, 77, (1.0, 2.0, 3.0), (0.1, 0.2, 0.3), ok=True, duration_s=1.5, l_min=19.0,
                  extra={"note": "x"})
    assert RunRecord.from_json(r.to_json()) == r
    with pytest.raises(BadInput, match="bad run record"):
        RunRecord.from_json({"seed": 1})


def test_u0_through_the_loop_fits_displacement_per_cm_of_d():
    """Runs at several planned d (no L_min in the loop): per-component slope through the origin and the
    residual covariance; θ is signed by the rotation sense like every entry."""
    rng = np.random.default_rng(5)
    recs = []
    for i in range(300):
        d = (6.0, 10.0, 14.0)[i % 3]
        recs.append(RunRecord(i, i, (1.5 * d + rng.normal(0, 0.5), -0.35 * d + rng.normal(0, 0.2),
                                     -0.05 * d + rng.normal(0, 0.1)), extra={"d_cm": d}))
    recs.append(RunRecord(300, 300, None, ok=False, reason="object never moved"))
    res = fit_primitive("U0", recs, rotation="cw")
    m = res.model
    assert m.kind == "analytic" and m.l_min is None and res.used == 300 and res.rejected == 1
    assert m.extra["per_d"] == pytest.approx([1.5, -0.35, 0.05], abs=0.02)      # θ: cw 0.05 rad/cm
    assert m.extra["per_d_range_cm"] == [6.0, 14.0]
    assert np.sqrt(np.diag(m.noise.cov)) == pytest.approx([0.5, 0.2, 0.1], rel=0.15)


def test_u0_through_the_loop_needs_several_travels():
    same = [RunRecord(i, i, (15.0, -3.0, -0.5), extra={"d_cm": 10.0}) for i in range(5)]
    with pytest.raises(BadInput, match="every run used d = 10 cm; cycle several"):
        fit_primitive("U0", same)
    with pytest.raises(BadInput, match="at least 3"):
        fit_primitive("U0", same[:2])

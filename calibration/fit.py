"""Fit primitive models from recorded calibration runs (Kim 2017, §3.3.4).

Each run gives the object's displacement in the primitive frame (the object starts at (0, 0, 0)
and the primitive is executed with phi = 0, Figure 3.4) and the robot's end pose relative to the
object's end pose.  Runs whose tracking failed are rejected and counted, never silently averaged.

Rotation convention (one for the whole project, documented in calibration/README.md): a run
records the object's *continuous* rotation, counter-clockwise positive, as the physics world and
the tracker report it (several turns stay several turns).  A model file stores theta as a
magnitude in the primitive's measured rotation sense, file theta = sense * measured rotation
(sense -1 for "rotation": "cw"), which is exactly how the planner's loader
(groundstation/planning/models.py) reads it back: internal theta = sense * file theta.  The
dissertation's U1 "cw" 4.899 rad is a 4.899 rad clockwise turn; Table 3.1 even lists 6.6 rad.
`angles="unwrapped"` (the default) takes plain sample statistics of those continuous angles.
`angles="circular"` is for external data known only modulo 2 pi: the circular mean (atan2 of
the mean sine and cosine) reported in [0, 2 pi), each sample taken as mean + wrap(theta - mean).
The robot's end heading is a pose, not a rotation: it is always fitted circularly, in [-pi, pi),
and not multiplied by the sense (the planner reads it as is).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from calibration.model_merge import today
from groundstation.errors import BadInput
from groundstation.geometry import wrap_array
from groundstation.planning.model_file import DEFAULT_UNITS, Gaussian, PrimitiveModel

ANGLE_MODES = ("unwrapped", "circular")
ROTATION_SENSES = {"cw": -1, "ccw": 1}


@dataclass(frozen=True)
class RunRecord:
    """One executed calibration run.

    displacement: object (dx cm, dy cm, dtheta rad) in the primitive frame; dtheta is the measured
        continuous rotation, counter-clockwise positive (not yet signed for the primitive's sense).
    robot_end: robot position minus object position (cm, cm) in the primitive frame and the robot's
        heading in that frame (rad), as in eq 3.9's X_r = X_o + omega_2; fitted in [-pi, pi).
    ok: False when tracking failed (lost tag, jump, timeout): the run is rejected by the fit.
    l_min: U0 only, the measured minimum right-side tail length (cm) at the stick-slip transition.
    """

    run_index: int
    seed: int
    displacement: tuple[float, float, float] | None
    robot_end: tuple[float, float, float] | None = None
    ok: bool = True
    reason: str = ""
    duration_s: float | None = None
    l_min: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"run": self.run_index, "seed": self.seed, "ok": self.ok,
                             "displacement": None if self.displacement is None else list(self.displacement),
                             "robot_end": None if self.robot_end is None else list(self.robot_end)}
        if self.reason:
            d["reason"] = self.reason
        if self.duration_s is not None:
            d["duration_s"] = self.duration_s
        if self.l_min is not None:
            d["l_min"] = self.l_min
        if self.extra:
            d["extra"] = self.extra
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any], where: str = "<runs>") -> RunRecord:
        try:
            disp = d.get("displacement")
            rob = d.get("robot_end")
            return cls(run_index=int(d["run"]), seed=int(d["seed"]), ok=bool(d.get("ok", True)),
                       displacement=None if disp is None else _triple(disp),
                       robot_end=None if rob is None else _triple(rob),
                       reason=str(d.get("reason", "")), duration_s=d.get("duration_s"),
                       l_min=d.get("l_min"), extra=dict(d.get("extra", {})))
        except (KeyError, TypeError, ValueError) as exc:
            raise BadInput(f"{where}: bad run record {d!r} ({exc}); delete the line or the run file") from exc


def _triple(v: Sequence[float]) -> tuple[float, float, float]:
    if len(v) != 3:
        raise ValueError("expected 3 numbers")
    return (float(v[0]), float(v[1]), float(v[2]))


@dataclass(frozen=True)
class FitResult:
    """The fitted entry plus the bookkeeping a lab needs to trust it."""

    model: PrimitiveModel
    used: int
    rejected: int
    rejected_reasons: dict[str, int]


def split_runs(records: Iterable[RunRecord]) -> tuple[list[RunRecord], Counter[str]]:
    """Good runs, and a count of rejected ones by reason (tracking failures, missing measurements)."""
    good: list[RunRecord] = []
    bad: Counter[str] = Counter()
    for r in records:
        if not r.ok:
            bad[r.reason or "tracking failure"] += 1
        elif r.displacement is None or not all(math.isfinite(x) for x in r.displacement):
            bad["no displacement measured"] += 1
        else:
            good.append(r)
    return good, bad


def circular_mean(theta: np.ndarray) -> float:
    """Mean direction in [0, 2 pi)."""
    return float(math.atan2(np.mean(np.sin(theta)), np.mean(np.cos(theta))) % (2 * math.pi))


def fit_gaussian(samples: np.ndarray, units: tuple[str, ...] = DEFAULT_UNITS, angles: str = "unwrapped",
                 angle_low: float = 0.0) -> Gaussian:
    """Sample mean and unbiased (n-1) covariance of an (n, 3) array, angles per the module docstring.

    angle_low: circular means are reported in [angle_low, angle_low + 2 pi): 0 for displacements
    (the dissertation's convention), -pi for the robot's end heading (so "straight on" is 0, not 6.28).
    """
    if angles not in ANGLE_MODES:
        raise BadInput(f"angle mode {angles!r} is unknown; use one of {', '.join(ANGLE_MODES)}")
    x = np.array(samples, dtype=float, copy=True)
    if x.ndim != 2 or x.shape[1] != len(units) or x.shape[0] < 2:
        raise BadInput(f"need at least 2 good runs of {len(units)} values to fit a covariance (got {x.shape}); "
                       f"record more runs")
    if angles == "circular":
        for j, u in enumerate(units):
            if u == "rad":
                mu = circular_mean(x[:, j])
                x[:, j] = mu + wrap_array(x[:, j] - mu)
    mean = x.mean(axis=0)
    cov = np.cov(x, rowvar=False, ddof=1)
    if angles == "circular":
        for j, u in enumerate(units):
            if u == "rad":
                mean[j] = (mean[j] - angle_low) % (2 * math.pi) + angle_low
    return Gaussian(mean=mean, cov=(cov + cov.T) / 2, samples=int(x.shape[0]))


def rotation_sign(rotation: str) -> int:
    """-1 for a clockwise primitive ("cw"), +1 for "ccw": file theta = sign * measured rotation."""
    if rotation not in ROTATION_SENSES:
        raise BadInput(f"rotation sense {rotation!r} is unknown; use 'cw' or 'ccw' (the model's 'rotation' key)")
    return ROTATION_SENSES[rotation]


def fit_primitive(name: str, records: Iterable[RunRecord], angles: str = "unwrapped",
                  source: str = "tailbot calibrate primitives", rotation: str = "cw") -> FitResult:
    """Fit a gaussian entry (U1, U2, ...) or, for U0, the analytic entry's L_min and its variance.

    rotation: the primitive's measured sense; the entry's theta is sign * measured rotation and the
    entry states `"rotation"` so the planner reads the same turn back (module docstring).
    """
    sign = rotation_sign(rotation)
    good, bad = split_runs(records)
    if name == "U0":
        if good and all(r.l_min is None and "d_cm" in r.extra for r in good):
            return _fit_u0_per_d(good, bad, source, rotation)
        return _fit_u0(good, bad, angles, source)
    if len(good) < 2:
        raise BadInput(f"primitive {name}: only {len(good)} good run(s) ({sum(bad.values())} rejected: "
                       f"{dict(bad)}); a covariance needs at least 2, record more runs")
    x = np.array([r.displacement for r in good], dtype=float)
    x[:, 2] *= sign
    disp = fit_gaussian(x, DEFAULT_UNITS, angles)
    rob = [r.robot_end for r in good if r.robot_end is not None]
    robot_end = fit_gaussian(np.array(rob), DEFAULT_UNITS, "circular", angle_low=-math.pi) if len(rob) >= 2 else None
    extra = {"rotation": rotation, "angles": angles, **_rejected_extra(bad), **_path_extra(good), **_timing_extra(good)}
    model = PrimitiveModel(name=name, kind="gaussian", displacement=disp, robot_end=robot_end, samples=len(good),
                           source=source, created=today(), extra=extra)
    return FitResult(model=model, used=len(good), rejected=sum(bad.values()), rejected_reasons=dict(bad))


def _path_extra(good: list[RunRecord]) -> dict[str, Any]:
    """`path_waypoint` (median over the runs that tracked the path, calibration/loop.path_waypoint):
    the planner checks obstacles along before -> waypoint -> after instead of the straight chord."""
    wps = [r.extra["path_waypoint"] for r in good if isinstance(r.extra.get("path_waypoint"), list | tuple)
           and len(r.extra["path_waypoint"]) == 2]
    if len(wps) < 2:
        return {}
    w = np.median(np.asarray(wps, float), axis=0)
    return {"path_waypoint": [round(float(w[0]), 3), round(float(w[1]), 3)]}


TIMING_SOURCE = ("fitted from the loop (calibration/README.md 'Primitive time'): the planner's time of a primitive is "
                 "(shortest Dubins u- + extra_init_length) / nav_speed + duration; duration's keys are what the runs "
                 "took from dispatch to rest beyond that geometric part")


def _timing_extra(good: list[RunRecord]) -> dict[str, Any]:
    """The model's `duration` keys measured from the runs (loop executors record `geometric_s`).

    Why: the planner's J1 counts, per primitive, the u- path lengths at nav speed (rrt node time) plus
    `Primitive.duration`; a run measures dispatch -> rest. So `duration` must be what the run took beyond
    that geometric part: gaussian entries get motion_s = its mean (init_s, termination_s 0: included);
    U0 (runs with `pull_cm`) the least-squares line residual = init_s + pull / drag_rate."""
    rows = [(r.duration_s - float(r.extra["geometric_s"]), r.extra.get("pull_cm")) for r in good
            if r.duration_s is not None and isinstance(r.extra.get("geometric_s"), int | float)]
    if len(rows) < 2 or len(rows) < len(good):
        return {}
    res = np.array([t for t, _ in rows])
    out: dict[str, Any] = {"init_s": 0.0, "termination_s": 0.0, "timing_source": TIMING_SOURCE,
                           "timing_residual_sd_s": round(float(res.std(ddof=1)), 3)}
    pulls = [p for _, p in rows]
    if all(isinstance(p, int | float) for p in pulls) and np.ptp(np.asarray(pulls, float)) > 1e-6:
        a = np.c_[np.ones(len(rows)), np.asarray(pulls, float) / 100.0]
        (t0, slope), *_ = np.linalg.lstsq(a, res, rcond=None)
        if slope <= 0:
            return {}
        out.update(init_s=round(max(float(t0), 0.0), 3), drag_rate=round(1.0 / float(slope), 4))
        out["timing_residual_sd_s"] = round(float(np.std(res - a @ np.array([t0, slope]), ddof=2)), 3)
        return out
    out["motion_s"] = round(float(res.mean()), 3)
    return out


def _rejected_extra(bad: Counter[str]) -> dict[str, Any]:
    return {"rejected_runs": sum(bad.values())} if bad else {}


MIN_PER_D_RUNS = 3


def _fit_u0_per_d(good: list[RunRecord], bad: Counter[str], source: str, rotation: str) -> FitResult:
    """U0 measured through the loop: the mean displacement per cm of planned travel d, and the scatter.

    Why: eq 3.8 says the object moves (d, 0, 2d/r); the loop's U0 does not (calibration/README.md, "U0 in
    the loop": about 1.5 d forward, some to the side, little rotation). Runs at several d (the loop
    executors cycle `u0_d_cm`) give, per component, the least-squares slope through the origin,
    per_d = Σ d·y / Σ d² (cm/cm, cm/cm, rad/cm; θ signed by the rotation sense like every entry), and
    the residuals' covariance as the entry's noise_cov. L_min (the tail study) is not measured here:
    merging keeps the base file's."""
    sign = rotation_sign(rotation)
    if len(good) < MIN_PER_D_RUNS:
        raise BadInput(f"primitive U0: only {len(good)} good run(s) ({sum(bad.values())} rejected: {dict(bad)}); "
                       f"a per-d fit needs at least {MIN_PER_D_RUNS}, record more runs")
    d = np.array([float(r.extra["d_cm"]) for r in good])
    if np.any(~np.isfinite(d)) or np.any(d <= 0):
        raise BadInput("primitive U0: a run's planned travel d_cm is not a positive number; the executor is wrong")
    if np.ptp(d) < 1e-9:
        raise BadInput(f"primitive U0: every run used d = {d[0]:g} cm; cycle several (--u0-d 6 10 14) so the "
                       f"fit can tell a gain from an offset")
    y = np.array([r.displacement for r in good], dtype=float)
    y[:, 2] *= sign
    per_d = (d @ y) / (d @ d)
    res = y - d[:, None] * per_d[None, :]
    cov = np.cov(res.T, ddof=1)
    noise = Gaussian(np.zeros(3), 0.5 * (cov + cov.T), len(good))
    extra = {"per_d": [round(float(v), 6) for v in per_d], "per_d_range_cm": [float(d.min()), float(d.max())],
             "rotation": rotation, **_rejected_extra(bad), **_timing_extra(good)}
    model = PrimitiveModel(name="U0", kind="analytic", samples=len(good), noise=noise, source=source,
                           created=today(), extra=extra)
    return FitResult(model=model, used=len(good), rejected=sum(bad.values()), rejected_reasons=dict(bad))


def _fit_u0(good: list[RunRecord], bad: Counter[str], angles: str, source: str) -> FitResult:
    """U0 is analytic (eq 3.8): calibration measures L_min (mean, unbiased variance) and, when the
    executor reports the eq-3.8 prediction as extra["predicted"], the residual noise covariance."""
    used = [r for r in good if r.l_min is not None and math.isfinite(r.l_min)]
    if len(good) - len(used):
        bad["no L_min measured"] += len(good) - len(used)
    if len(used) < 2:
        raise BadInput(f"primitive U0: only {len(used)} run(s) with an L_min measurement ({dict(bad)}); "
                       f"record more runs")
    lm = np.array([r.l_min for r in used], dtype=float)
    if np.any(lm <= 0):
        raise BadInput("primitive U0: a recorded L_min is <= 0 cm; the executor's measurement is wrong")
    noise = None
    extra = _rejected_extra(bad)
    if all("predicted" in r.extra for r in used):
        res = np.array([r.displacement for r in used]) - np.array([r.extra["predicted"] for r in used], dtype=float)
        res[:, 2] = wrap_array(res[:, 2])
        g = fit_gaussian(res, ("cm", "cm", "cm"))        # residuals are small: no circular statistics
        noise = Gaussian(np.zeros(3), g.cov, g.samples)
        extra["residual_mean"] = [round(float(x), 6) for x in g.mean]
    model = PrimitiveModel(name="U0", kind="analytic", samples=len(used), l_min=float(lm.mean()),
                           l_min_var=float(lm.var(ddof=1)), noise=noise, source=source, created=today(),
                           extra=extra)
    return FitResult(model=model, used=len(used), rejected=sum(bad.values()), rejected_reasons=dict(bad))

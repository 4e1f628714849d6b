"""Primitive models (Kim 2017 §3.3) behind one interface, loaded from a model file (CONTRACTS.md).

A primitive moves the object by a displacement given in the *primitive frame*: x along the push
direction phi, y to its left, theta the object's rotation. The model file states the displacement in
cm/cm/rad for the rotation sense it was measured in (`rotation`, "cw" in the dissertation, §3.5.3);
the mirrored sense flips y and theta. Internally everything is metres and radians, and a *sense*
is -1 (clockwise) or +1 (counter-clockwise). The file's theta is the continuous rotation as a
magnitude in that sense (never wrapped: "cw" 4.899 is a 4.899 rad clockwise turn, internal
theta = sense * file theta); `tailbot calibrate primitives` writes exactly that (calibration/fit.py).

Kinds: `analytic` (U0, the pulley model of eq 3.8, with a small added variance), `gaussian` (U1/U2,
eqs 3.9/3.10: mean + covariance) and `table` (a set of recorded/simulated displacement samples,
resampled with replacement).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.errors import BadInput
from groundstation.planning.model_file import (  # noqa: F401  (models_dir, resolve_model: documented here too)
    KINDS,
    SCHEMA,
    EntryReader,
    PrimitiveModel,
    models_dir,
    parse_model_file,
    read_model_doc,
    resolve_model,
)

MOTIONS = ("drag_fine", "drag", "strike", "hook_tow", "snare_drag", "hook_strike")
SENSES = {"cw": -1, "ccw": 1}
CM = 0.01


@dataclass(frozen=True)
class RobotModel:
    """The car as the planner sees it: a Dubins car with a navigation speed."""

    turning_radius: float = 0.30
    nav_speed: float = 0.4
    body_radius: float = 0.12
    mass: float = 0.7


@dataclass(frozen=True)
class Primitive:
    """One motion primitive U = <u-, u, u+> (§3.3). Vectorised over nodes and particles.

    `mean`/`cov`/`table` are object displacements in the primitive frame (m, m, rad) with theta
    already signed for `measured_sense`. `robot_end_*` is the robot's rest pose after u+ relative to
    the object's new pose, in the primitive frame. `geometry` holds the executor geometry in metres.
    """

    name: str
    kind: str
    motion: str
    measured_sense: int
    speed: float
    mean: np.ndarray
    cov: np.ndarray
    table: np.ndarray | None
    robot_end_mean: np.ndarray
    robot_end_cov: np.ndarray
    geometry: dict[str, float] = field(default_factory=dict)
    d_range: tuple[float, float] = (0.0, 0.0)
    object_radius: float = 0.075
    timeout: float = 10.0
    description: str = ""
    timing: dict[str, float] = field(default_factory=dict)
    path_waypoint: tuple[float, float] | None = None   # (along, left) fractions of the chord, measured sense
    per_d: np.ndarray | None = None    # analytic, loop-calibrated: mean displacement per m of d (x, y, θ/m)

    # ----------------------------------------------------------------------------- object model
    def sample_param(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Free primitive parameter per node: U0's object travel d; 0 for the others."""
        if self.kind == "analytic":
            return rng.uniform(self.d_range[0], self.d_range[1], n)
        return np.zeros(n)

    def nominal(self, param: np.ndarray, sense: np.ndarray | int | None = None) -> np.ndarray:
        """Predicted (mean) displacement (n, 3) in the primitive frame."""
        param = np.atleast_1d(np.asarray(param, float))
        if self.kind == "analytic":
            d = param
            if self.per_d is not None:         # measured through the loop (calibration/fit.py)
                out = d[:, None] * self.per_d[None, :]
            else:                              # eq 3.8: the object moves d and turns 2d/r
                out = np.stack([d, np.zeros_like(d), self.measured_sense * 2.0 * d / self.object_radius], axis=-1)
        else:
            out = np.broadcast_to(self.mean, (param.shape[0], 3)).copy()
        return self._mirror(out, sense)

    def sample(self, rng: np.random.Generator, param: np.ndarray, p: int,
               sense: np.ndarray | int | None = None) -> np.ndarray:
        """Displacement samples (n, p, 3) in the primitive frame (Algorithm 3, SAMPLE(U, phi))."""
        param = np.atleast_1d(np.asarray(param, float))
        n = param.shape[0]
        if self.kind == "table":
            idx = rng.integers(0, self.table.shape[0], (n, p))
            out = self.table[idx]
        else:
            base = self.nominal(param)[:, None, :]
            z = rng.standard_normal((n, p, 3))
            out = base + z @ _chol(self.cov).T
        if sense is not None:
            _flip_rows(out, np.asarray(sense) != self.measured_sense)
        return out

    def _mirror(self, disp: np.ndarray, sense) -> np.ndarray:
        if sense is None:
            return disp
        s = np.broadcast_to(np.asarray(sense), disp.shape[:1])
        flip = s != self.measured_sense
        disp = disp.copy()
        disp[flip, 1:] *= -1.0
        return disp

    def sample_robot_end(self, rng: np.random.Generator, obj_new: np.ndarray, phi: np.ndarray,
                         sense: np.ndarray, n: int) -> np.ndarray:
        """Robot rest poses (n, 3) drawn from N(X_L, Sigma_2) around the nominal (eqs 3.9/3.10)."""
        nominal = self.robot_end(obj_new, phi, sense, np.zeros(len(np.atleast_1d(phi))))
        z = rng.standard_normal((nominal.shape[0], n, 3)) @ _chol(self.robot_end_cov).T
        out = nominal[:, None, :] + rotate(z, phi[:, None])
        return out

    # ----------------------------------------------------------------------------- robot geometry
    def approach_pose(self, obj: np.ndarray, phi: np.ndarray, sense: np.ndarray) -> np.ndarray:
        """Pose (n, 3) the u- Dubins path must reach; the rest of u- is in `extra_init_length`.

        Matches motion.describe (hil/README.md car motion recipes): drags start beside the object
        heading along phi and wrap a full circle round it; strikes stand on the tangent run-up that
        enters the lock circle at its point behind the object.
        """
        obj = np.atleast_2d(obj)
        s = np.broadcast_to(np.asarray(sense, float), phi.shape)
        g = self.geometry
        if self.motion in ("drag_fine", "drag"):
            # a straight lead-in on the wrap tangent lays the tail out behind the car
            return _compose(obj, phi, np.full_like(phi, -g.get("lead_in", 0.6)), -s * g["wrap_radius"], phi)
        if self.motion == "strike":
            # a straight lead-in (`strike_lead_in`) before the standing start lays the tail out behind
            back = g["strike_reach"] + g.get("strike_runup", 0.5) + g.get("strike_lead_in", 0.0)
            ph = strike_phi(g, phi, s)
            return _compose(obj, ph, np.full_like(phi, -g["strike_radius"]), s * back, ph - s * math.pi / 2)
        return _compose(obj, phi, np.zeros_like(phi), s * g["wind_radius"], phi + math.pi)

    def start_pose(self, obj: np.ndarray, phi: np.ndarray, sense: np.ndarray) -> np.ndarray:
        """Pose (n, 3) where the object-moving motion u starts (the end of u-)."""
        obj = np.atleast_2d(obj)
        s = np.broadcast_to(np.asarray(sense, float), phi.shape)
        g = self.geometry
        if self.motion in ("drag_fine", "drag"):
            return _compose(obj, phi, np.zeros_like(phi), -s * g["wrap_radius"], phi)
        if self.motion == "strike":
            ph = strike_phi(g, phi, s)
            return _compose(obj, ph, np.full_like(phi, -g["strike_radius"]), s * g["strike_reach"],
                            ph - s * math.pi / 2)
        return self.approach_pose(obj, phi, sense)

    def extra_init_length(self) -> float:
        """Path length of u- after the Dubins approach (the drags' wrap circles, the strike run-up)."""
        g = self.geometry
        if self.motion in ("drag_fine", "drag"):
            return g.get("lead_in", 0.6) + 2.0 * math.pi * g["wrap_radius"] * g.get("wind_turns", 1.0)
        if self.motion == "strike":
            return g.get("strike_lead_in", 0.0) + g.get("strike_runup", 0.5)
        return 0.0

    def motion_end_pose(self, obj: np.ndarray, phi: np.ndarray, sense: np.ndarray,
                        param: np.ndarray, obj_new: np.ndarray) -> np.ndarray:
        """Robot pose (n, 3) when u ends, before u+."""
        if self.motion == "drag_fine":
            return _compose(obj, phi, self.pull_length(param), -self._sense(sense, phi) * self.pull_offset(), phi)
        if self.motion in ("strike", "hook_strike"):
            g = self.geometry
            s = np.broadcast_to(np.asarray(sense, float), phi.shape)
            frac = (g["strike_turns"] % 1.0) * 2.0 * math.pi
            # the lock circle is entered at its point behind the object, heading -sense*pi/2
            ang = math.pi + s * frac
            px = g["strike_radius"] * np.cos(ang)
            py = s * g["strike_reach"] + g["strike_radius"] * np.sin(ang)
            ph = strike_phi(g, phi, s) if self.motion == "strike" else phi
            return _compose(np.atleast_2d(obj), ph, px, py, ph - s * math.pi / 2 + s * frac)
        return self.robot_end(obj_new, phi, sense, param)

    def motion_path(self, obj: np.ndarray, phi: np.ndarray, sense: np.ndarray, param: np.ndarray,
                    obj_new: np.ndarray, k: int = 12, *,
                    poses: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Robot positions (n, 3k, 2) along u, the wrap/wind of u- and its straight lead-in, for collision checks.

        `poses`: this primitive's (approach_pose, start_pose, motion_end_pose) for these arguments, when the
        caller has them already (the tree builder): the same values, not computed twice."""
        obj = np.atleast_2d(obj)
        s = np.broadcast_to(np.asarray(sense, float), phi.shape)
        if poses is None:
            poses = (self.approach_pose(obj, phi, sense), self.start_pose(obj, phi, sense),
                     self.motion_end_pose(obj, phi, sense, param, obj_new))
        appr, start, end = poses
        g = self.geometry
        t = np.linspace(0.0, 1.0, k)[None, :, None]
        line = start[:, None, :2] + t * (end[:, None, :2] - start[:, None, :2])
        ang = np.linspace(0.0, 2.0 * math.pi, k, endpoint=False)[None, :]
        if self.motion in ("strike", "hook_strike"):
            ph = strike_phi(g, phi, s) if self.motion == "strike" else phi
            c = _compose(obj, ph, np.zeros_like(phi), s * g["strike_reach"], ph)
            rad = g["strike_radius"]
        elif self.motion in ("hook_tow", "snare_drag"):
            c, rad = obj, g["wind_radius"]
        else:
            c, rad = obj, g["wrap_radius"]
        circle = np.stack([c[:, 0:1] + rad * np.cos(ang), c[:, 1:2] + rad * np.sin(ang)], axis=-1)
        # the straight part of u- after the Dubins approach (lead-in, run-up) must be free as well
        lead = appr[:, None, :2] + t * (start[:, None, :2] - appr[:, None, :2])
        return np.concatenate([circle, line, lead], axis=1)

    def transition_path(self, before: np.ndarray, after: np.ndarray, sense: np.ndarray | int) -> list[np.ndarray]:
        """Points (each (..., 2)) of the object's path before -> after for obstacle checks: the chord,
        or via the calibrated `path_waypoint` (mirrored for the other rotation sense)."""
        if self.path_waypoint is None:
            return [before, after]
        along, left = self.path_waypoint
        d = after - before
        sn = np.asarray(sense)
        sn = sn.reshape(sn.shape + (1,) * (before.ndim - 1 - sn.ndim))      # (n,) senses for (n, P, 2) points
        lat = (left * np.where(sn == self.measured_sense, 1.0, -1.0))[..., None]
        w = before + along * d + lat * np.stack([-d[..., 1], d[..., 0]], axis=-1)
        return [before, w, after]

    def pull_offset(self) -> float:
        """U0: lateral offset (m) of the line the car pulls along, on the wrap side (default: the wrap
        radius, i.e. straight on from the wrap tangent; 0 = on the object's own line)."""
        return self.geometry.get("pull_offset", self.geometry.get("wrap_radius", 0.0))

    def pull_length(self, param: np.ndarray | float) -> np.ndarray:
        """U0: the car's travel along the pull line, from the object's abscissa: `take_up` + 2d.

        Why: eq 3.8's 2d counts from a chain lying taut round the object; a wrap laid loose (so that it
        does not push the object, calibration/README.md "U0: the pulley recipe") first needs `take_up` of
        pull (measured) before the loop closes on the object and the pulley phase begins (default 0)."""
        return self.geometry.get("take_up", 0.0) + 2.0 * np.asarray(param, float)

    @staticmethod
    def _sense(sense: np.ndarray | int, phi: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.asarray(sense, float), np.shape(phi))

    def has_free_termination(self) -> bool:
        """True when u+ is a Dubins path to the rest pose; drags and plain strikes stop where u ends."""
        return self.motion in ("hook_strike", "hook_tow")

    def robot_end(self, obj_new: np.ndarray, phi: np.ndarray, sense: np.ndarray,
                  param: np.ndarray, obj: np.ndarray | None = None) -> np.ndarray:
        """Nominal robot rest pose (n, 3) after u+."""
        phi = np.atleast_1d(phi)
        if self.motion == "strike" and obj is not None:
            return self.motion_end_pose(obj, phi, sense, param, obj_new)
        if self.motion == "drag_fine" and obj is not None:
            return _compose(np.atleast_2d(obj), phi, self.pull_length(param) - self.geometry["reverse"],
                            -self._sense(sense, phi) * self.pull_offset(), phi)
        obj_new = np.atleast_2d(obj_new)
        rel = np.broadcast_to(self.robot_end_mean, (phi.shape[0], 3)).copy()
        s = np.broadcast_to(np.asarray(sense), phi.shape)
        rel[s != self.measured_sense, 1:] *= -1.0
        return _compose(obj_new, phi, rel[:, 0], rel[:, 1], phi + rel[:, 2])

    def duration(self, param: np.ndarray) -> np.ndarray:
        """Seconds of the fixed parts: wrap/wind (end of u-), u, and u+ except a free Dubins u+.

        Measured times in the model file (`init_s`, `motion_s`, `termination_s`, `drag_rate`) win over
        the geometric estimate (path length / commanded speed), which underestimates loaded drags (§3.7.1).
        """
        param = np.atleast_1d(np.asarray(param, float))
        t = self.timing
        if t:
            init = t.get("init_s", self.extra_init_length() / self.speed)
            term = t.get("termination_s", 0.0)
            if self.kind == "analytic":
                motion = self.pull_length(param) / t.get("drag_rate", self.speed)
            else:
                motion = np.full(param.shape, t.get("motion_s", float(self._geometric_duration(param)[0])))
            return init + motion + term
        return self._geometric_duration(param)

    def _geometric_duration(self, param: np.ndarray) -> np.ndarray:
        g, v = self.geometry, self.speed
        if self.motion == "drag_fine":
            return (self.extra_init_length() + self.pull_length(param) + g["reverse"]) / v
        if self.motion == "drag":
            travel = self.mean[0] + self.robot_end_mean[0]
            return np.full(param.shape, (self.extra_init_length() + travel) / v)
        wind = 0.0
        if "wind_turns" in g:
            wind = 2.0 * math.pi * g["wind_radius"] * g["wind_turns"] / max(self.geometry.get("wind_speed", 0.4), 1e-6)
        if self.motion in ("strike", "hook_strike"):
            t = 2.0 * math.pi * g["strike_radius"] * g["strike_turns"] / v
            return np.full(param.shape, wind + t)
        if self.motion == "hook_tow":
            return np.full(param.shape, 2.0 * wind + g["tow"] / v)
        # snare_drag: wind, then drag while unwinding
        return np.full(param.shape, 2.0 * wind + (self.mean[0] + self.robot_end_mean[0]) / v)


def rotate(v: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Rotate the (x, y) part of primitive-frame vectors by phi into the world frame (theta kept)."""
    c, s = np.cos(phi), np.sin(phi)
    out = np.empty(np.broadcast_shapes(v.shape, np.shape(phi) + (3,)), dtype=np.result_type(v, np.float64))
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    out[..., 2] = v[..., 2]
    return out


def _compose(base: np.ndarray, phi: np.ndarray, dx, dy, heading) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    out = np.empty((np.shape(phi)[0], 3))
    out[:, 0] = base[:, 0] + c * dx - s * dy
    out[:, 1] = base[:, 1] + s * dx + c * dy
    out[:, 2] = np.mod(heading, 2.0 * math.pi)
    return out


def _flip_rows(out: np.ndarray, flip: np.ndarray) -> None:
    """Mirror y and theta in place (the other rotation sense) of the rows `flip` (one bool for all rows, or
    one per row); `out` is always a fresh array. Why slices: a whole-batch flip is the common case."""
    flip = np.broadcast_to(flip, out.shape[:1])
    if flip.all():
        out[:, :, 1:] *= -1.0
    elif flip.any():
        out[flip, :, 1:] *= -1.0


_CHOL: dict[tuple[tuple[int, ...], bytes], np.ndarray] = {}


def _chol(cov: np.ndarray) -> np.ndarray:
    """Cholesky factor that tolerates the dissertation's singular covariances (zero theta variance).

    Cached by the covariance's value: SAMPLE asks for the same few factors every round."""
    cov = np.asarray(cov, float)
    key = (cov.shape, cov.tobytes())
    hit = _CHOL.get(key)
    if hit is None:
        w, v = np.linalg.eigh(cov)
        hit = v @ np.diag(np.sqrt(np.clip(w, 0.0, None)))
        hit.setflags(write=False)
        if len(_CHOL) >= 1024:          # a calibration campaign may try many covariances: stay bounded
            _CHOL.clear()
        _CHOL[key] = hit
    return hit


# ------------------------------------------------------------------------------------------- model file


@dataclass(frozen=True)
class Model:
    """A loaded model file: primitives by name, the robot, tail length and object radius."""

    primitives: dict[str, Primitive]
    robot: RobotModel
    tail_length: float
    object_radius: float
    source: str
    path: str

    def primitive(self, name: str) -> Primitive:
        if name not in self.primitives:
            raise BadInput(f"unknown primitive {name!r} in model {self.path}; known: {', '.join(self.primitives)}")
        return self.primitives[name]


def load_model(ref: str | Path = "paper", *, tail_length: float | None = None,
               object_radius: float | None = None) -> Model:
    """Load and validate a model file; `tail_length`/`object_radius` (m) override the file's values."""
    doc, path = read_model_doc(ref)
    return parse_model(doc, str(path), tail_length=tail_length, object_radius=object_radius)


def _to_si(v: np.ndarray) -> np.ndarray:
    """cm, cm, rad -> m, m, rad for vectors (..., 3)."""
    return v * np.array([CM, CM, 1.0])


def _cov_to_si(c: np.ndarray) -> np.ndarray:
    s = np.array([CM, CM, 1.0])
    return c * np.outer(s, s)


def parse_model(doc: Any, where: str = "<model>", *, tail_length: float | None = None,
                object_radius: float | None = None) -> Model:
    """The planner's view (SI units, signed theta, executor geometry) of a document `model_file` validates."""
    mf = parse_model_file(doc, where)
    r = EntryReader(where)
    rob, tail, objd = (mf.extra.get(key, {}) for key in ("robot", "tail", "object"))
    for key, val in (("robot", rob), ("tail", tail), ("object", objd)):
        if not isinstance(val, dict):
            r.fail(key, "must be an object")
    robot = RobotModel(
        turning_radius=r.num(rob, "turning_radius_cm", "robot.", 30.0, positive=True) * CM,
        nav_speed=r.num(rob, "nav_speed", "robot.", 0.4, positive=True),
        body_radius=r.num(rob, "body_radius_cm", "robot.", 12.0, positive=True) * CM,
        mass=r.num(rob, "mass", "robot.", 0.7, positive=True),
    )
    L = tail_length if tail_length is not None else r.num(tail, "length_cm", "tail.", 70.0, positive=True) * CM
    rad = object_radius if object_radius is not None else r.num(objd, "radius_cm", "object.", 7.5, positive=True) * CM
    out = {name: _primitive(r, pm, L, rad) for name, pm in mf.primitives.items()}
    return Model(primitives=out, robot=robot, tail_length=L, object_radius=rad, source=mf.source, path=where)


def strike_phi(g: dict[str, float], phi: Any, sense: Any) -> Any:
    """The direction the strike's layout (lock circle, run-up, lead-in) is built along: φ turned by
    `strike_aim` away from the circle's side. Why: the tail throws the object along the chain's motion where
    it hits, which is not the circle's tangent at the object but inclined towards the circle's centre
    (calibration/README.md "Strike circle": 25° at reach 90 cm); aiming the layout by that much throws
    along φ."""
    return phi - sense * g.get("strike_aim", 0.0)


_GEOMETRY_KEYS = ("wrap_radius_cm", "reverse_cm", "strike_radius_cm", "strike_reach_cm", "strike_runup_cm",
                  "wind_radius_cm", "tow_cm", "min_drag_cm", "lead_in_cm", "strike_lead_in_cm", "pull_offset_cm", "take_up_cm")
_OPTIONAL_LENGTHS = ("strike_lead_in_cm", "pull_offset_cm", "take_up_cm")
_NEEDS = {"strike": ("strike_radius", "strike_reach", "strike_turns"),
          "hook_strike": ("strike_radius", "strike_reach", "strike_turns", "wind_turns"),
          "hook_tow": ("wind_turns", "tow"), "snare_drag": ("wind_turns",), "drag_fine": ("reverse",)}


@dataclass(frozen=True)
class _Displacement:
    """An entry's object model in SI units with theta signed for its measured sense."""

    mean: np.ndarray
    cov: np.ndarray
    table: np.ndarray | None = None
    d_range: tuple[float, float] = (0.0, 0.0)
    per_d: np.ndarray | None = None


def _primitive(r: EntryReader, pm: PrimitiveModel, L: float, rad: float) -> Primitive:
    """Why: the entry's planner keys (kept in `extra` by the shared reader) become executor geometry."""
    p, pre = pm.extra, f"primitives.{pm.name}."
    rot = p.get("rotation", "cw")
    if rot not in SENSES:
        r.fail(pre + "rotation", f"must be 'cw' or 'ccw', got {rot!r}")
    sense = SENSES[rot]
    motion = p.get("motion", "drag_fine" if pm.kind == "analytic" else None)
    if motion is None:
        motion = {"U1": "drag", "U2": "strike"}.get(pm.name)
    if motion not in MOTIONS:
        r.fail(pre + "motion", f"must be one of {', '.join(MOTIONS)}, got {motion!r}")
    timing = {k: r.num(p, k, pre, lo=0.0) for k in ("init_s", "motion_s", "termination_s") if k in p}
    if "drag_rate" in p:
        timing["drag_rate"] = r.num(p, "drag_rate", pre, positive=True)
    end = pm.robot_end
    disp = _displacement(r, pm, pre, sense, L)
    return Primitive(
        name=pm.name, kind=pm.kind, motion=motion, measured_sense=sense,
        speed=r.num(p, "speed", pre, 0.4, positive=True), mean=disp.mean, cov=disp.cov, table=disp.table,
        robot_end_mean=_to_si(end.mean) if end else np.zeros(3),
        robot_end_cov=_cov_to_si(end.cov) if end else np.zeros((3, 3)),
        geometry=_geometry(r, p, pre, motion), d_range=disp.d_range, object_radius=rad,
        timeout=r.num(p, "timeout_s", pre, 10.0, positive=True), description=str(p.get("description", "")),
        timing=timing, path_waypoint=_waypoint(r, p, pre), per_d=disp.per_d,
    )


def _geometry(r: EntryReader, p: dict, pre: str, motion: str) -> dict[str, float]:
    """Executor geometry in metres (turn counts as they are), with the keys the motion needs."""
    geometry: dict[str, float] = {}
    for key in _GEOMETRY_KEYS:
        if key in p:           # an optional length may be 0 (= none)
            geometry[key[:-3]] = r.num(p, key, pre, positive=key not in _OPTIONAL_LENGTHS,
                                       lo=0.0 if key in _OPTIONAL_LENGTHS else None) * CM
    for key in ("strike_turns", "wind_turns"):
        if key in p:
            geometry[key] = r.num(p, key, pre, positive=True)
    if "strike_aim_deg" in p:           # optional: the strike's layout turned about the object (see strike_phi)
        geometry["strike_aim"] = math.radians(r.num(p, "strike_aim_deg", pre, lo=-90.0))
    geometry.setdefault("wrap_radius", 0.20)
    geometry.setdefault("wind_radius", geometry["wrap_radius"])
    for key in _NEEDS.get(motion, ()):
        if key not in geometry:
            unit = "" if key.endswith("turns") else "_cm"
            r.fail(pre + key + unit, f"missing; motion {motion!r} needs it")
    return geometry


def _displacement(r: EntryReader, pm: PrimitiveModel, pre: str, sense: int, L: float) -> _Displacement:
    p = pm.extra
    if pm.kind != "analytic" and "per_d" in p:
        r.fail(pre + "per_d", "only an analytic (U0) entry has a displacement per cm of d; remove it")
    sign = np.array([1.0, 1.0, sense])
    if pm.kind == "gaussian":
        assert pm.displacement is not None          # the shared reader requires mean and cov
        return _Displacement(_to_si(pm.displacement.mean) * sign,
                             _cov_to_si(pm.displacement.cov) * np.outer(sign, sign))
    if pm.kind == "table":
        assert pm.table is not None
        table = _to_si(pm.table) * sign
        return _Displacement(table.mean(axis=0), np.cov(table.T) if table.shape[0] > 1 else np.zeros((3, 3)),
                             table=table)
    if p.get("model", "pulley") != "pulley":
        r.fail(pre + "model", f"unknown analytic model {p.get('model')!r}; the only one is 'pulley' (eq 3.8)")
    if pm.l_min is None:
        r.fail(pre + "L_min_cm", "missing; add it")
    lmin = pm.l_min * CM
    if lmin >= L:
        r.fail(pre + "L_min_cm", f"must be shorter than the tail ({L / CM:.1f} cm)")
    d_max = (L - lmin) / 2.0          # the robot drags 2d <= L - L_min (eq 3.8)
    d_min = min(r.num(p, "d_min_cm", pre, 2.0, positive=True) * CM, d_max)
    cov = _cov_to_si(pm.noise.cov) if pm.noise is not None else np.diag([1e-6, 1e-6, 1e-4])
    per_d = None
    if "per_d" in p:
        g = r.matrix(p, "per_d", pre, (3,))
        if not 0.05 <= g[0] <= 10.0:
            r.fail(pre + "per_d", f"x per cm of d must be in 0.05..10 (eq 3.8: 1), got {g[0]:g}; recalibrate U0")
        per_d = np.array([g[0], g[1], sense * g[2] / CM])
    return _Displacement(np.zeros(3), cov, d_range=(d_min, d_max), per_d=per_d)


def _waypoint(r: EntryReader, p: dict, pre: str) -> tuple[float, float] | None:
    if "path_waypoint" not in p:
        return None
    wp = r.matrix(p, "path_waypoint", pre, (2,))
    if not (0.0 <= wp[0] <= 1.0 and -1.0 <= wp[1] <= 1.0):
        r.fail(pre + "path_waypoint", f"must be [along 0..1, left -1..1] fractions of the chord, got {wp.tolist()}")
    return (float(wp[0]), float(wp[1]))

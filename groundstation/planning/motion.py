"""What the robot must drive for one primitive: geometry the fleet layer compiles into a motion script.

`describe(primitive, object_pose, phi, sense, param, model)` returns a `RobotMotion`: the approach
pose the u- Dubins path must reach, then u- tail (wrap/wind), u (object-moving) and u+ as segments
named after docs/interfaces.md §3 (LINE / ARC / STRIKE / WIND / UNWIND / HOOK), in arena coordinates.
Angles: sweep in rad, + CCW; turns, + CCW. Speeds m/s, negative = reverse.

This is the one definition of each primitive's robot motion: `tailbot sim` compiles it
(fleet/scripts.compile_robot_motion) for the firmware executor, and the calibration campaign
(hil/calibration_world.WorldExecutor) runs the very same compiled script, so the measured model and
the executed motion agree. Recipes (primitive frame: object at the origin, x along phi, sense s):
drag (U0/U1) = lead-in LINE on y = -s*wrap_radius, ARC round the object (`wind_turns`), LINE
along phi; strike (U2) = stop on the tangent of the lock circle centred (0, s*strike_reach), HOLD,
run-up LINE at strike speed, STRIKE at lock for `strike_turns`. Numbers: calibration/models/paper.json
and calibration/README.md ("Fidelity").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from groundstation.geometry import Pose
from groundstation.planning import dubins
from groundstation.planning.models import Model, Primitive, strike_phi
from protocol import motion as PM
from protocol import script as S


@dataclass(frozen=True)
class MotionSegment:
    """One planned segment: the wire's `protocol.script.Segment` the car runs, and its phase.

    Why: the planner emits what the car executes (no second segment type to translate); the phase
    (u- | u | u+) is for plots and logs and stays on the ground."""

    segment: S.Segment
    phase: str = "u"

    @property
    def kind(self) -> str:
        """LINE | ARC | STRIKE | WIND | UNWIND | HOLD | HOOK."""
        return S.KINDS[self.segment.kind]

    @property
    def end(self) -> str:
        """DISTANCE | OBJECT_STOPPED | HOOKED | UNHOOKED | TIME."""
        return S.END_NAMES[self.segment.end]


def segment(kind: str, speed: float, end: str, timeout: float, phase: str, x: float = 0.0, y: float = 0.0,
            arg: float = 0.0, z: float = 0.0) -> MotionSegment:
    """A planned segment from names (docs/interfaces.md §3): LINE x, y = end point, arg = OBJECT_STOPPED
    minimum distance; ARC x, y = centre, arg = sweep rad (+ CCW); STRIKE x, y = strike circle centre,
    arg = sweep, z = radius; WIND/UNWIND arg = turns, z = radius; HOOK speed 1 arm / 0 disarm. HOLD and
    HOOK end on TIME unless given another condition (DISTANCE means "when done")."""
    code = S.kind_of(kind)
    e = S.END_NAMES.index(end)
    if code in (S.HOLD, S.HOOK) and e == S.END_NAMES.index("DISTANCE"):
        e = S.END_NAMES.index("TIME")
    if code == S.HOOK:
        speed = 1.0 if speed else 0.0
    return MotionSegment(S.Segment(code, speed, e, timeout, arg, x, y, z), phase)


@dataclass(frozen=True)
class RobotMotion:
    """The robot side of one primitive, in arena coordinates."""

    primitive: str
    motion: str
    approach_pose: Pose           # the u- Dubins path ends here
    start_pose: Pose              # where the object-moving motion u starts
    end_pose: Pose                # predicted rest pose after u+
    segments: tuple[MotionSegment, ...]
    geometry: dict[str, float] = field(default_factory=dict)


def _pose(a: np.ndarray) -> Pose:
    return (float(a[0]), float(a[1]), float(a[2]))


WRAP_TURNS = 1.0        # drag wrap: turns round the object before the pull
APPROACH_CLEARANCE = 0.30   # m, car centre to object centre along u- (tail ~ on the car's path)
DRAG_CLEARANCE = 0.20       # the drags' approach pose itself lies wrap_radius (0.24 m) from the object
DRAG_LEAD_IN = 0.6          # m of straight approach on the wrap tangent before the wrap circle
STRIKE_RUNUP = 0.5      # m of straight run-up at strike speed before the lock circle (hil/README.md)
STRIKE_STANDING_START = True   # stop at the approach pose, then accelerate on the run-up from rest
STRIKE_HOLD = 0.3       # s standing still before the run-up (the tail settles behind the car)
STRIKE_FINAL_TURN = 1   # u- ends turning with (+1) or against (-1) the strike's sense (chain side)


def _frame(obj: Pose, phi: float, dx: float, dy: float, heading: float) -> Pose:
    """The point (dx, dy) of the primitive frame (object at the origin, x along phi) in the arena."""
    c, s = math.cos(phi), math.sin(phi)
    return (obj[0] + c * dx - s * dy, obj[1] + s * dx + c * dy, float(np.mod(heading, 2 * math.pi)))


def _line(p: np.ndarray, phi: float, dist: float, speed: float, end: str, timeout: float, phase: str,
          end_arg: float = 0.0) -> MotionSegment:
    return segment("LINE", speed, end, timeout, phase, float(p[0] + dist * math.cos(phi)),
                   float(p[1] + dist * math.sin(phi)), arg=end_arg)


def describe(prim: Primitive, obj: Pose, phi: float, sense: int, param: float, model: Model,
             obj_after: Pose | None = None) -> RobotMotion:
    """Segments after the approach pose for primitive `prim` applied to the object at `obj`."""
    o = np.asarray(obj, float)[None]
    ph = np.array([phi])
    s = np.array([sense])
    pa = np.array([param])
    after = np.asarray(obj_after if obj_after is not None else obj, float)[None]
    appr = _pose(prim.approach_pose(o, ph, s)[0])
    start = prim.start_pose(o, ph, s)[0]
    end = prim.robot_end(after, ph, s, pa, obj=o)[0]
    g = prim.geometry
    v = prim.speed
    tmo = prim.timeout
    segs: list[MotionSegment] = []
    # clearance: how far u- (Dubins) should keep the car from the object (planning/validity.Clearance):
    # the tail follows the car's path and would push the object before u starts
    geo: dict[str, float] = {"phi": float(phi), "sense": float(sense), "object_x": float(obj[0]),
                             "object_y": float(obj[1]),
                             "clearance": DRAG_CLEARANCE if prim.motion in ("drag", "drag_fine") else APPROACH_CLEARANCE}
    ox, oy = float(obj[0]), float(obj[1])
    if prim.motion in ("drag_fine", "drag"):
        segs, appr = _drag(prim, obj, phi, sense, param, start, geo)
    elif prim.motion in ("strike", "hook_strike"):
        mend = prim.motion_end_pose(o, ph, s, pa, after)[0] if prim.motion == "hook_strike" else end
        segs, appr = _strike(prim, obj, phi, sense, model, appr, geo, mend, end)
    elif prim.motion == "hook_tow":
        segs.append(segment("HOOK", 1, "DISTANCE", 1.0, "u-"))
        segs.append(segment("WIND", v, "HOOKED", tmo, "u-", ox, oy, arg=sense * g["wind_turns"], z=g["wind_radius"]))
        segs.append(_line(start, phi, g["tow"], v, "DISTANCE", tmo, "u"))
        ax, ay = float(after[0, 0]), float(after[0, 1])
        segs.append(segment("UNWIND", v, "UNHOOKED", tmo, "u+", ax, ay, arg=-sense * g["wind_turns"],
                            z=g["wind_radius"]))
        segs.append(segment("HOOK", 0, "DISTANCE", 1.0, "u+"))
        geo.update(wind_radius=g["wind_radius"], wind_turns=g["wind_turns"], tow_distance=g["tow"])
    else:  # snare_drag
        segs.append(segment("WIND", v, "DISTANCE", tmo, "u-", ox, oy, arg=sense * g["wind_turns"], z=g["wind_radius"]))
        reach = float(prim.mean[0] + prim.robot_end_mean[0])
        segs.append(_line(start, phi, reach + 0.5, v, "OBJECT_STOPPED", tmo, "u", end_arg=0.3))
        geo.update(wind_radius=g["wind_radius"], wind_turns=g["wind_turns"], expected_drag_distance=reach)
    return RobotMotion(primitive=prim.name, motion=prim.motion, approach_pose=appr, start_pose=_pose(start),
                       end_pose=_pose(end), segments=tuple(segs), geometry=geo)


def _drag(prim: Primitive, obj: Pose, phi: float, sense: int, param: float, start: np.ndarray,
          geo: dict[str, float]) -> tuple[list[MotionSegment], Pose]:
    """U0/U1 (drag_fine, drag): lead-in, wrap round the object, pull along phi; and the approach pose."""
    g, v, tmo = prim.geometry, prim.speed, prim.timeout
    ox, oy = float(obj[0]), float(obj[1])
    segs: list[MotionSegment] = []
    # Wrap (hil/README.md "car motion recipes"): u- ends on the wrap tangent before the object,
    # heading phi; `wind_turns` (0.9) of a circle round the object on `wrap_radius` (just above
    # the steering-lock radius) lays the tail round it; then u pulls straight on along phi.
    rw = g["wrap_radius"]
    turns = g.get("wind_turns", WRAP_TURNS)
    # a straight lead-in lays the tail out behind the car (the Dubins path may end on an arc)
    appr = _frame(obj, phi, -g.get("lead_in", DRAG_LEAD_IN), -sense * rw, phi)
    segs.append(segment("LINE", v, "DISTANCE", tmo, "u-", float(start[0]), float(start[1])))
    segs.append(segment("ARC", v, "DISTANCE", tmo, "u-", ox, oy, arg=sense * turns * 2 * math.pi))
    geo.update(wrap_radius=rw, wrap_turns=turns)
    if prim.motion == "drag_fine":
        d = float(param)
        # pull along the line `pull_offset` beside the object (calibration/README.md "U0 in the loop")
        pull = np.asarray(_frame(obj, phi, 0.0, -sense * prim.pull_offset(), phi), float)
        # `take_up` (default 0) first closes a loosely laid wrap on the object (models.Primitive.pull_length)
        pull_len = float(prim.pull_length(d))
        segs.append(_line(pull, phi, pull_len, v, "DISTANCE", tmo, "u"))
        segs.append(_line(pull, phi, pull_len - g["reverse"], -v, "DISTANCE", tmo, "u+"))
        geo.update(object_distance=d, drag_distance=pull_len, reverse_distance=g["reverse"],
                   take_up=g.get("take_up", 0.0))
    else:
        # drive on until the object has stopped (it slips out of the unrolled tail), but at least
        # min_drag (the tail must first tighten round the object), at most `far`
        mind = g.get("min_drag", 0.3)
        far = max(float(prim.mean[0] + prim.robot_end_mean[0]), mind) + 0.5
        segs.append(_line(start, phi, far, v, "OBJECT_STOPPED", tmo, "u", end_arg=mind))
        geo.update(expected_drag_distance=far - 0.5, min_drag_distance=mind)
    return segs, appr


def _strike(prim: Primitive, obj: Pose, phi: float, sense: int, model: Model, appr: Pose, geo: dict[str, float],
            mend: np.ndarray, end: np.ndarray) -> tuple[list[MotionSegment], Pose]:
    """U2 (strike, hook_strike): run-up (or hook and wind) then the strike at lock; and the approach pose
    (`mend`, `end`: where a hook strike's motion ends and the predicted rest pose its u+ drives to)."""
    g, v, tmo = prim.geometry, prim.speed, prim.timeout
    ox, oy = float(obj[0]), float(obj[1])
    segs: list[MotionSegment] = []
    if prim.motion == "hook_strike":
        segs.append(segment("HOOK", 1, "DISTANCE", 1.0, "u-"))
        segs.append(segment("WIND", 0.4, "HOOKED", tmo, "u-", ox, oy, arg=sense * g["wind_turns"],
                            z=g["wind_radius"]))
    if prim.motion == "strike":
        phi = float(strike_phi(g, phi, sense))       # the layout is aimed (models.strike_phi); geo keeps φ
    cx = ox - math.sin(phi) * sense * g["strike_reach"]
    cy = oy + math.cos(phi) * sense * g["strike_reach"]
    if prim.motion == "strike":
        # run-up (hil/README.md): reach strike speed on the tangent that enters the lock circle at
        # its point behind the object (primitive frame (-R, sense*reach), heading -sense*pi/2)
        rs = g["strike_radius"]
        entry = _frame(obj, phi, -rs, sense * g["strike_reach"], phi - sense * math.pi / 2)
        stop = _frame(obj, phi, -rs, sense * (g["strike_reach"] + g.get("strike_runup", STRIKE_RUNUP)),
                      phi - sense * math.pi / 2)
        if g.get("strike_lead_in", 0.0) > 0.0:
            # the Dubins u- usually ends on an arc, which leaves the chain curled beside the car; a
            # straight lead-in (appr is `strike_lead_in` further out) lays it out behind, so the
            # strike depends less on what the previous primitive left
            segs.append(segment("LINE", model.robot.nav_speed, "DISTANCE", tmo, "u-", stop[0], stop[1]))
        else:
            appr = stop
        if STRIKE_STANDING_START:
            segs.append(segment("HOLD", 0.0, "TIME", STRIKE_HOLD, "u-"))
        segs.append(segment("LINE", v, "DISTANCE", tmo, "u-", entry[0], entry[1]))
    segs.append(segment("STRIKE", v, "DISTANCE", tmo, "u", cx, cy, arg=sense * g["strike_turns"] * 2 * math.pi,
                        z=g["strike_radius"]))
    if prim.motion == "hook_strike":
        segs.append(segment("HOOK", 0, "UNHOOKED", 2.0, "u"))
        # u+ of a plain strike is left to the next primitive's u- (the car stops where the strike
        # ends; a Dubins path planned from a predicted pose would drag the tail over the object)
        for piece in dubins.pieces(mend, end, model.robot.turning_radius):
            segs.append(_piece_segment(piece, model.robot.nav_speed, tmo, "u+"))
    geo.update(strike_radius=g["strike_radius"], strike_centre_x=cx, strike_centre_y=cy,
               strike_turns=g["strike_turns"], strike_speed=v)
    if prim.motion == "strike" and g.get("strike_lead_in", 0.0) > 0.0:
        # u- ends on an arc turning like the strike, so the chain trails on the same side every time
        geo["final_turn"] = float(STRIKE_FINAL_TURN * sense)
    return segs, appr


def _piece_segment(piece: dubins.Piece, speed: float, timeout: float, phase: str) -> MotionSegment:
    if piece.kind == "LINE":
        return segment("LINE", speed, "DISTANCE", timeout, phase, piece.end[0], piece.end[1])
    assert piece.centre is not None
    return segment("ARC", speed, "DISTANCE", timeout, phase, piece.centre[0], piece.centre[1], arg=piece.sweep)


def navigation(from_pose: Pose, to_pose: Pose, model: Model,
               pieces: list[dubins.Piece] | None = None) -> tuple[MotionSegment, ...]:
    """u-: the Dubins path from the robot's pose to the approach pose (the shortest, or `pieces`), as
    LINE/ARC segments."""
    if pieces is None:
        pieces = dubins.pieces(from_pose, to_pose, model.robot.turning_radius)
    return tuple(_piece_segment(p, model.robot.nav_speed, 60.0, "u-") for p in pieces)


def trace(start: Pose, segments: tuple[MotionSegment, ...], step: float = 0.03,
          lock_radius: float = 0.233) -> list[tuple[str, np.ndarray]]:
    """Robot positions along segments (for plots; protocol.motion): [(phase, points (k, 2))] for the
    segments that move the car."""
    x, y, h = start
    out: list[tuple[str, np.ndarray]] = []
    for sg in segments:
        pts = PM.samples(sg.segment, x, y, h, step, lock_radius)
        x, y, h = pts[-1]
        if len(pts) > 1:
            out.append((sg.phase, np.asarray(pts, float)[:, :2]))
    return out

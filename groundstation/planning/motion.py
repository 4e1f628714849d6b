"""What the robot must drive for one primitive: geometry the fleet layer compiles into a motion script.

`describe(primitive, object_pose, phi, sense, param, model)` returns a `RobotMotion`: the approach
pose the u- Dubins path must reach, then u- tail (wrap/wind), u (object-moving) and u+ as segments
named after docs/interfaces.md §3 (LINE / ARC / STRIKE / WIND / UNWIND / HOOK), in arena coordinates.
Angles: sweep in rad, + CCW; turns, + CCW. Speeds m/s, negative = reverse.

This is the one definition of each primitive's robot motion: `tailbot sim` compiles it
(fleet/compile.compile_robot_motion) for the firmware executor, and the calibration campaign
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

from groundstation.planning import dubins
from groundstation.planning.models import Model, Primitive

Pose = tuple[float, float, float]


@dataclass(frozen=True)
class MotionSegment:
    """One closed-loop behaviour of the executor (docs/interfaces.md §3)."""

    kind: str                     # LINE | ARC | STRIKE | WIND | UNWIND | HOOK
    speed: float                  # m/s (< 0 reverse); HOOK: 1 arm / 0 disarm
    end: str                      # DISTANCE | OBJECT_STOPPED | HOOKED | UNHOOKED | TIME
    timeout: float                # s
    x: float = 0.0                # LINE: end point; ARC/WIND/UNWIND/STRIKE: centre
    y: float = 0.0
    sweep: float = 0.0            # ARC/STRIKE: rad (+ CCW); WIND/UNWIND: turns (+ CCW)
    radius: float = 0.0           # ARC/STRIKE/WIND/UNWIND radius
    end_arg: float = 0.0          # OBJECT_STOPPED: minimum distance before the check (m)
    phase: str = "u"              # u- | u | u+ (for plots and logs)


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
    return MotionSegment("LINE", speed, end, timeout, float(p[0] + dist * math.cos(phi)),
                         float(p[1] + dist * math.sin(phi)), end_arg=end_arg, phase=phase)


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
    # clearance: how far u- (Dubins) should keep the car from the object (fleet compile.Clearance):
    # the tail follows the car's path and would push the object before u starts
    geo: dict[str, float] = {"phi": float(phi), "sense": float(sense), "object_x": float(obj[0]),
                             "object_y": float(obj[1]),
                             "clearance": DRAG_CLEARANCE if prim.motion in ("drag", "drag_fine") else APPROACH_CLEARANCE}
    ox, oy = float(obj[0]), float(obj[1])
    if prim.motion in ("drag_fine", "drag"):
        # Wrap (hil/README.md "car motion recipes"): u- ends on the wrap tangent before the object,
        # heading phi; `wind_turns` (0.9) of a circle round the object on `wrap_radius` (just above
        # the steering-lock radius) lays the tail round it; then u pulls straight on along phi.
        rw = g["wrap_radius"]
        turns = g.get("wind_turns", WRAP_TURNS)
        # a straight lead-in lays the tail out behind the car (the Dubins path may end on an arc)
        appr = _frame(obj, phi, -DRAG_LEAD_IN, -sense * rw, phi)
        segs.append(MotionSegment("LINE", v, "DISTANCE", tmo, float(start[0]), float(start[1]), phase="u-"))
        segs.append(MotionSegment("ARC", v, "DISTANCE", tmo, ox, oy, sweep=sense * turns * 2 * math.pi, radius=rw,
                                  phase="u-"))
        geo.update(wrap_radius=rw, wrap_turns=turns)
        if prim.motion == "drag_fine":
            d = float(param)
            # pull along the line `pull_offset` beside the object (calibration/README.md "U0 in the loop")
            pull = np.asarray(_frame(obj, phi, 0.0, -sense * prim.pull_offset(), phi), float)
            segs.append(_line(pull, phi, 2.0 * d, v, "DISTANCE", tmo, "u"))
            back = 2.0 * d - g["reverse"]
            segs.append(_line(pull, phi, back, -v, "DISTANCE", tmo, "u+"))
            geo.update(object_distance=d, drag_distance=2.0 * d, reverse_distance=g["reverse"])
        else:
            # drive on until the object has stopped (it slips out of the unrolled tail), but at least
            # min_drag (the tail must first tighten round the object), at most `far`
            mind = g.get("min_drag", 0.3)
            far = max(float(prim.mean[0] + prim.robot_end_mean[0]), mind) + 0.5
            segs.append(_line(start, phi, far, v, "OBJECT_STOPPED", tmo, "u", end_arg=mind))
            geo.update(expected_drag_distance=far - 0.5, min_drag_distance=mind)
    elif prim.motion in ("strike", "hook_strike"):
        if prim.motion == "hook_strike":
            segs.append(MotionSegment("HOOK", 1, "DISTANCE", 1.0, phase="u-"))
            segs.append(MotionSegment("WIND", 0.4, "HOOKED", tmo, ox, oy, sweep=sense * g["wind_turns"],
                                      radius=g["wind_radius"], phase="u-"))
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
                segs.append(MotionSegment("LINE", model.robot.nav_speed, "DISTANCE", tmo, stop[0], stop[1],
                                          phase="u-"))
            else:
                appr = stop
            if STRIKE_STANDING_START:
                segs.append(MotionSegment("HOLD", 0.0, "TIME", STRIKE_HOLD, phase="u-"))
            segs.append(MotionSegment("LINE", v, "DISTANCE", tmo, entry[0], entry[1], phase="u-"))
        segs.append(MotionSegment("STRIKE", v, "DISTANCE", tmo, cx, cy, sweep=sense * g["strike_turns"] * 2 * math.pi,
                                  radius=g["strike_radius"], phase="u"))
        if prim.motion == "hook_strike":
            segs.append(MotionSegment("HOOK", 0, "UNHOOKED", 2.0, phase="u"))
            # u+ of a plain strike is left to the next primitive's u- (the car stops where the strike
            # ends; a Dubins path planned from a predicted pose would drag the tail over the object)
            mend = prim.motion_end_pose(o, ph, s, pa, after)[0]
            for piece in dubins.pieces(mend, end, model.robot.turning_radius):
                segs.append(_piece_segment(piece, model.robot.nav_speed, tmo, "u+"))
        geo.update(strike_radius=g["strike_radius"], strike_centre_x=cx, strike_centre_y=cy,
                   strike_turns=g["strike_turns"], strike_speed=v)
        if prim.motion == "strike" and g.get("strike_lead_in", 0.0) > 0.0:
            # u- ends on an arc turning like the strike, so the chain trails on the same side every time
            geo["final_turn"] = float(STRIKE_FINAL_TURN * sense)
    elif prim.motion == "hook_tow":
        segs.append(MotionSegment("HOOK", 1, "DISTANCE", 1.0, phase="u-"))
        segs.append(MotionSegment("WIND", v, "HOOKED", tmo, ox, oy, sweep=sense * g["wind_turns"],
                                  radius=g["wind_radius"], phase="u-"))
        segs.append(_line(start, phi, g["tow"], v, "DISTANCE", tmo, "u"))
        ax, ay = float(after[0, 0]), float(after[0, 1])
        segs.append(MotionSegment("UNWIND", v, "UNHOOKED", tmo, ax, ay, sweep=-sense * g["wind_turns"],
                                  radius=g["wind_radius"], phase="u+"))
        segs.append(MotionSegment("HOOK", 0, "DISTANCE", 1.0, phase="u+"))
        geo.update(wind_radius=g["wind_radius"], wind_turns=g["wind_turns"], tow_distance=g["tow"])
    else:  # snare_drag
        segs.append(MotionSegment("WIND", v, "DISTANCE", tmo, ox, oy, sweep=sense * g["wind_turns"],
                                  radius=g["wind_radius"], phase="u-"))
        reach = float(prim.mean[0] + prim.robot_end_mean[0])
        segs.append(_line(start, phi, reach + 0.5, v, "OBJECT_STOPPED", tmo, "u", end_arg=0.3))
        geo.update(wind_radius=g["wind_radius"], wind_turns=g["wind_turns"], expected_drag_distance=reach)
    return RobotMotion(primitive=prim.name, motion=prim.motion, approach_pose=appr, start_pose=_pose(start),
                       end_pose=_pose(end), segments=tuple(segs), geometry=geo)


def _piece_segment(piece: dubins.Piece, speed: float, timeout: float, phase: str) -> MotionSegment:
    if piece.kind == "LINE":
        return MotionSegment("LINE", speed, "DISTANCE", timeout, piece.end[0], piece.end[1], phase=phase)
    assert piece.centre is not None
    r = math.hypot(piece.start[0] - piece.centre[0], piece.start[1] - piece.centre[1])
    return MotionSegment("ARC", speed, "DISTANCE", timeout, piece.centre[0], piece.centre[1], sweep=piece.sweep,
                         radius=r, phase=phase)


def navigation(from_pose: Pose, to_pose: Pose, model: Model) -> tuple[MotionSegment, ...]:
    """u-: the Dubins path from the robot's pose to the approach pose, as LINE/ARC segments."""
    return tuple(_piece_segment(p, model.robot.nav_speed, 60.0, "u-")
                 for p in dubins.pieces(from_pose, to_pose, model.robot.turning_radius))


def trace(start: Pose, segments: tuple[MotionSegment, ...], step: float = 0.03) -> list[tuple[str, np.ndarray]]:
    """Approximate robot positions along segments (for plots): [(phase, points (k, 2))]."""
    x, y, h = start
    out: list[tuple[str, np.ndarray]] = []
    for sg in segments:
        if sg.kind == "LINE":
            pts = np.linspace([x, y], [sg.x, sg.y], max(2, int(math.hypot(sg.x - x, sg.y - y) / step) + 1))
            if math.hypot(sg.x - x, sg.y - y) > 1e-9:
                h = math.atan2(sg.y - y, sg.x - x) + (math.pi if sg.speed < 0 else 0.0)
            x, y = sg.x, sg.y
        elif sg.kind in ("ARC", "STRIKE", "WIND", "UNWIND"):
            sweep = sg.sweep * (2 * math.pi if sg.kind in ("WIND", "UNWIND") else 1.0)
            a0 = math.atan2(y - sg.y, x - sg.x)
            r = sg.radius if sg.kind != "ARC" else math.hypot(x - sg.x, y - sg.y)
            if sg.kind == "STRIKE":
                r = sg.radius
                # the robot circles at steering lock; its circle touches the current position
                cx, cy = x - math.sin(h) * math.copysign(r, sweep), y + math.cos(h) * math.copysign(r, sweep)
                a0 = math.atan2(y - cy, x - cx)
            else:
                cx, cy = sg.x, sg.y
            k = max(2, int(abs(sweep) * r / step) + 1)
            a = a0 + np.linspace(0, sweep, k)
            pts = np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])
            x, y = float(pts[-1, 0]), float(pts[-1, 1])
            h = h + sweep
        else:
            continue
        out.append((sg.phase, pts))
    return out


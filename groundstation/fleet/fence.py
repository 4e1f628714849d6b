"""The geofence seen from the ground station: a breach named as one, and the script that brings a car back.

Why: the firmware fails a script whose car leaves the FENCE_X x FENCE_Y box (TAILBOT_FAULT_FENCE), and
any later script of a car still outside would fail at its first tick, so retrying blind cannot work
(issue 30: every later script of r1 failed "at once with the same breach"). ArduPilot's fence either
brings the vehicle back inside or stops; here the executive sends one `back_inside` script (the
firmware lets a script started outside, or right after a breach, run while it goes at most 0.15 m
further out), else it stops
the run with the breach as the reason.
"""

from __future__ import annotations

import math
from typing import Any

from groundstation.fleet import scripts as FS
from groundstation.geometry import Pose
from protocol import messages as M
from protocol import script as S

FENCE_DEFAULT = (2.59, 2.135)        # firmware/params.py's FENCE_X, FENCE_Y
INSIDE_MARGIN = 0.30                 # m inside the fence the recovery drives to

# How far inside the fence a plan keeps a car's nominal path (issue 30: nominal multi-car paths came within
# 0.13-0.17 m of it, and a breach stops the car). The firmware judges the fence on its pose estimate, not on
# the plan, so the margin is what lies between the two, each part measured or a dimension, none tuned:
ESTIMATE_JUMP = 0.09                 # m: a late fix's jump of the estimate plus the stop from 0.4 m/s, measured
#                                      on the lab path under load (firmware/failsafe.py's recovery allowance)
TRACK_ERROR = 0.01                   # m: the tracker's position error on a car's tag (tests/tracking/test_accuracy)
CAR_HALF_WIDTH = 0.065               # m: half the car's width (hil/params.py car_width 0.13): the car follows its
#                                      path to within this (a pair car rides beside its partner's chain)
FENCE_MARGIN = ESTIMATE_JUMP + TRACK_ERROR + CAR_HALF_WIDTH      # 0.165 m


def fence_of(session: Any) -> tuple[float, float]:
    """The car's FENCE_X, FENCE_Y as its parameters say (the firmware defaults until they are read)."""
    params = getattr(getattr(session, "params", None), "params", {}) or {}
    out = []
    for name, default in zip(("FENCE_X", "FENCE_Y"), FENCE_DEFAULT, strict=True):
        p = params.get(name)
        out.append(float(p.value) if p is not None else default)
    return out[0], out[1]


def fences(sessions: Any) -> tuple[float, float]:
    """The tightest fence of the cars (each FENCE_X, FENCE_Y as `fence_of` reads it)."""
    boxes = [fence_of(s) for s in sessions] or [FENCE_DEFAULT]
    return min(b[0] for b in boxes), min(b[1] for b in boxes)


def plan_box(arena_half: tuple[float, float], wall_margin: float, fence: tuple[float, float] | None = None,
             margin: float = FENCE_MARGIN) -> tuple[float, float]:
    """Half sizes of the box a plan keeps car paths inside: the walls less `wall_margin`, and the fence
    (the firmware defaults when None) less `margin`, whichever is tighter on each axis."""
    fx, fy = fence if fence is not None else FENCE_DEFAULT
    return (min(arena_half[0] - wall_margin, fx - margin), min(arena_half[1] - wall_margin, fy - margin))


def breach(session: Any, faults_before: int) -> dict[str, Any] | None:
    """The car's first TAILBOT_FAULT_FENCE since `faults_before` (its record), else None."""
    for f in session.faults[faults_before:]:
        if int(f["code"]) == M.TAILBOT_FAULT_FENCE:
            return f
    return None


def outside_by(pose: Pose, fence: tuple[float, float]) -> float:
    """Metres the pose lies outside the fence box (<= 0: inside)."""
    return max(abs(pose[0]) - fence[0], abs(pose[1]) - fence[1])


def back_inside(pose: Pose, fence: tuple[float, float], script_id: int, lim: FS.CarLimits | None = None,
                margin: float = INSIDE_MARGIN) -> FS.Compiled:
    """A script from `pose` to `margin` m inside the fence that never goes further out.

    Facing out: reverse straight in; facing in: drive straight in; along the fence: a quarter circle
    at the turning radius towards the inside, then straight in."""
    lim = lim or FS.CarLimits()
    x, y, h = pose
    ox, oy = abs(x) - fence[0], abs(y) - fence[1]
    nx, ny = (math.copysign(1.0, x), 0.0) if ox >= oy else (0.0, math.copysign(1.0, y))   # outward normal
    need = max(outside_by(pose, fence), 0.0) + margin
    c = math.cos(h) * nx + math.sin(h) * ny                      # heading along the outward normal
    speed = 0.2
    moves: list[FS.Move] = []
    if abs(c) >= 0.5:
        moves.append(FS.Move("line", speed=-speed if c > 0 else speed, length=min(need / abs(c), 1.5)))
    else:
        left = math.cos(h) * (-ny) - math.sin(h) * (-nx) > 0       # the inside lies to the car's left
        r = lim.turning_radius
        moves.append(FS.Move("arc", speed=speed, sweep=(math.pi / 2) * (1 if left else -1), radius=r))
        moves.append(FS.Move("line", speed=speed, length=max(need - r, 0.1)))
    segs: list[S.Segment] = []
    poses: list[Pose] = []
    p = pose
    for m in moves:
        seg, p = FS.propagate(p, m, lim)
        segs.append(seg)
        poses.append(p)
    return FS.Compiled(S.Script(script_id, segs, role=FS.ROLE_SOLO), tuple(poses), 0.0, ("fence",) * len(segs))

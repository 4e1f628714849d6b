"""The motion model of a script segment: where it ends and the poses along it, from a start pose.

Why: the car's executor (firmware/executor.py), the compiler (groundstation/fleet/scripts.py), the
planner's traces and the plots must agree on what a segment does; this is its one definition,
tested against the firmware (tests/firmware/mp/executor_cases.py). MicroPython-safe: math only,
tuples, no typing at run time. The car runs its part, `turn` and `split_target` in protocol/script.py (the
module it loads for uploads), which this module builds on and re-exports; the rest stays on the ground.

What the firmware does, per kind (angles rad, + CCW; poses (x, y, heading)):
  LINE    drives (reversing when speed < 0) along the line from its start to (x, y); it ends
          there facing along the line (reversing: facing away from the end).
  ARC     circles the centre (x, y) at its start distance; `arg` is the angle it goes round the
          centre, which is also its heading change, in either direction of travel. A forward ARC
          with arg > 0 has the centre on its left; a reversing one with arg > 0 on its right.
  WIND / UNWIND  as ARC, `arg` turns (2 pi rad each) on radius z round (x, y).
  STRIKE  steers at lock until its heading changed by `arg`: it runs on its own circle of radius
          z (the lock radius; `lock_radius` when z is 0), centre on the side sign(arg) * sign(speed)
          (+ left). The centre the planner sends in (x, y) is not used by the car.
  SPLIT   role 1 (arg 1) drives z straight along (speed > 0) or against its heading; role 0 waits.
  HOLD, HOOK  do not move. DOCK / PAIR are refused by the car at upload (ValueError here).
"""

import math

from protocol import script as S
from protocol.geometry import TWO_PI, wrap
from protocol.script import split_target, turn

__all__ = ["TWO_PI", "end_pose", "samples", "script_samples", "split_target", "turn", "turn_centre", "wrap"]


def turn_centre(x, y, h, sweep, speed, radius):
    """Centre of the circle of `radius` tangent to (x, y, h) that a turn of `sweep` (heading change)
    runs on at `speed`: on the left when sweep and speed have the same sign, else on the right."""
    k = (-1.0 if sweep < 0 else 1.0) * (-1.0 if speed < 0 else 1.0)
    return x - k * radius * math.sin(h), y + k * radius * math.cos(h)


def _circle(seg, x, y, h, lock_radius):
    """(centre x, centre y, radius, sweep) of a turning segment started at (x, y, h); DOCK/PAIR raise."""
    if seg.kind == S.DOCK or seg.kind == S.PAIR:
        raise ValueError("DOCK/PAIR segments are not run by the car; dock with LINE/ARC segments ending DOCKED")
    sweep, r, _ = turn(seg.kind, seg.arg, seg.z, x, y, seg.x, seg.y)
    if seg.kind == S.STRIKE:
        if r <= 0.0:
            r = lock_radius
        cx, cy = turn_centre(x, y, h, sweep, seg.speed, r)
        return cx, cy, r, sweep
    return seg.x, seg.y, r, sweep


def end_pose(seg, x, y, h, lock_radius=0.233):
    """Nominal (x, y, heading) where segment `seg` started at (x, y, h) ends (`lock_radius`: the
    STRIKE circle when the segment gives none). ValueError for DOCK/PAIR."""
    k = seg.kind
    if k == S.LINE:
        dx, dy = seg.x - x, seg.y - y
        if math.sqrt(dx * dx + dy * dy) <= 1e-9:
            return seg.x, seg.y, h
        a = math.atan2(dy, dx)
        return seg.x, seg.y, (wrap(a + math.pi) if seg.speed < 0 else a)
    if k == S.SPLIT:
        bx, by = split_target(x, y, h, seg.speed, seg.arg, seg.z)
        return bx, by, h
    if k == S.ARC or k == S.WIND or k == S.UNWIND or k == S.STRIKE or k == S.DOCK or k == S.PAIR:
        cx, cy, r, sweep = _circle(seg, x, y, h, lock_radius)
        a = math.atan2(y - cy, x - cx) + sweep
        return cx + r * math.cos(a), cy + r * math.sin(a), wrap(h + sweep)
    return x, y, h          # HOLD, HOOK


def samples(seg, x, y, h, step=0.02, lock_radius=0.233):
    """Poses along `seg` started at (x, y, h), about `step` m apart: the start first, the end last
    (just the start for a segment that does not move). The fractions t = i / (n - 1) are computed
    as numpy.linspace(0, 1, n) does (bit for bit), so the ground station's old samplers agree."""
    k = seg.kind
    out = [(x, y, h)]
    ex, ey, eh = end_pose(seg, x, y, h, lock_radius)
    if k == S.LINE or k == S.SPLIT:
        d = math.sqrt((ex - x) * (ex - x) + (ey - y) * (ey - y))
        if d < 1e-9:
            return out
        n = max(2, int(d / step))
        for i in range(1, n - 1):
            t = i * (1.0 / (n - 1))
            out.append((x + t * (ex - x), y + t * (ey - y), eh))
    elif k == S.ARC or k == S.WIND or k == S.UNWIND or k == S.STRIKE:
        cx, cy, r, sweep = _circle(seg, x, y, h, lock_radius)
        a0 = math.atan2(y - cy, x - cx)
        n = max(2, int(abs(sweep) * r / step))
        for i in range(1, n - 1):
            t = i * (1.0 / (n - 1))
            out.append((cx + r * math.cos(a0 + t * sweep), cy + r * math.sin(a0 + t * sweep), wrap(h + t * sweep)))
    else:
        return out
    out.append((ex, ey, eh))
    return out


def script_samples(script, x, y, h, step=0.02, lock_radius=0.233):
    """Poses along a whole script from (x, y, h): the start, then each segment's samples after its start."""
    out = [(x, y, h)]
    for seg in script.segments:
        pts = samples(seg, x, y, h, step, lock_radius)
        out.extend(pts[1:])
        x, y, h = pts[-1]
    return out

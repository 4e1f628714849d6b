"""Motion scripts (protocol/script.py) in arena frame, and what the compiler predicts of them.

A primitive U = <u-, u, u+> (dissertation §3.3) reaches the compiler as a planner `RobotMotion`
(groundstation/planning/motion.py: its segments are already the wire's `protocol.script.Segment`s)
or a `PrimitiveMotion` of robot-relative `Move`s. u- is the Dubins path from the robot's current pose
to the start pose, chosen by the validity checker (groundstation/planning/validity.py) and written
here as LINE/ARC segments. Where a segment ends and the poses along it come from the one motion
model, protocol/motion.py, which the car's executor runs too. The MOCCT recipes that build scripts
for TRANSIT, TRANSFER, docking, pair towing and SPLIT live in groundstation/mocct/recipes.py and
docking.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from groundstation.geometry import Pose
from groundstation.planning.validity import Clearance, approach_pieces, back_off_move, room_move
from protocol import messages as M
from protocol import motion
from protocol import script as S

if TYPE_CHECKING:
    from groundstation.planning.motion import RobotMotion

END_DISTANCE, END_OBJECT_STOPPED, END_DOCKED = M.TAILBOT_END_DISTANCE, M.TAILBOT_END_OBJECT_STOPPED, M.TAILBOT_END_DOCKED
END_UNDOCKED, END_HOOKED, END_UNHOOKED, END_TIME = (M.TAILBOT_END_UNDOCKED, M.TAILBOT_END_HOOKED,
                                                    M.TAILBOT_END_UNHOOKED, M.TAILBOT_END_TIME)
ROLE_SOLO, ROLE_ANCHOR, ROLE_FOLLOWER, ROLE_LEADER = (M.TAILBOT_ROLE_SOLO, M.TAILBOT_ROLE_ANCHOR,
                                                      M.TAILBOT_ROLE_FOLLOWER, M.TAILBOT_ROLE_LEADER)


@dataclass(frozen=True)
class CarLimits:
    """What the compiler needs to know about a car: Dubins radius, speeds, timeout slack."""

    turning_radius: float = 0.30
    speed: float = 0.4               # transit/drag speed, m/s
    timeout_factor: float = 2.0      # segment timeout = factor * nominal duration + margin
    timeout_margin: float = 2.0


@dataclass(frozen=True)
class Move:
    """One robot motion, relative to the robot's pose when it starts.

    kind: "line" (length m along the heading; reverse when speed < 0), "arc" (on a circle of
    `radius` whose centre is on the left for sweep > 0, on the right for sweep < 0; forward the
    heading turns by `sweep`, reversing by -sweep: the car backs round the same circle), "strike"
    (the same at steering lock), "wind"/"unwind" (`turns` round a centre `radius` to the left for
    turns > 0, to the right for turns < 0; reversing turns the other way), "hold" (`duration` s),
    "hook" (arm 1 / 0). `end` is the TAILBOT_END_* condition and `end_arg` its argument.
    """

    kind: str
    speed: float = 0.0
    length: float = 0.0
    sweep: float = 0.0
    radius: float = 0.0
    turns: float = 0.0
    duration: float = 0.0
    arm: int = 1
    end: int = END_DISTANCE
    end_arg: float = 0.0
    timeout: float = 0.0             # 0: from the nominal duration


@dataclass(frozen=True)
class PrimitiveMotion:
    """Executor-level description of one planned primitive: where u starts, and the moves of u and u+."""

    name: str
    start: Pose
    moves: tuple[Move, ...]
    retreat: tuple[Move, ...] = ()
    target: int = -1                 # object tag id, -1 none


@dataclass(frozen=True)
class Compiled:
    """A script plus what the compiler predicts: robot pose after each segment, u- length."""

    script: S.Script
    poses: tuple[Pose, ...]
    approach_length: float
    phases: tuple[str, ...] = field(default=())     # "u-", "u", "u+" (or action names) per segment

    @property
    def end_pose(self) -> Pose:
        return self.poses[-1]


def segment_timeout(length: float, speed: float, lim: CarLimits) -> float:
    """Timeout of a segment `length` m long at `speed`: `timeout_factor` x nominal + `timeout_margin`."""
    nominal = length / max(abs(speed), 1e-3)
    return min(lim.timeout_factor * nominal + lim.timeout_margin, S.MAX_TIMEOUT)


def line_to(x: float, y: float, speed: float, length: float, lim: CarLimits, end: int = END_DISTANCE,
            end_arg: float = 0.0, extra: float = 0.0) -> S.Segment:
    """A LINE to (x, y) timed for `length` m at `speed` (plus `extra` s)."""
    return S.Segment(S.LINE, speed, end, segment_timeout(length, speed, lim) + extra, end_arg, x, y)


def approach(robot: Pose, start: Pose, lim: CarLimits, speed: float | None = None,
             clear: Clearance | None = None) -> tuple[list[S.Segment], list[Pose], float]:
    """u-: the shortest Dubins path robot -> start (that keeps `clear`, when given) as LINE/ARC segments,
    their end poses, its length."""
    v = speed if speed is not None else lim.speed
    segs: list[S.Segment] = []
    poses: list[Pose] = []
    total = 0.0
    for p in approach_pieces(robot, start, lim.turning_radius, clear):
        if p.kind == "LINE":
            segs.append(line_to(p.end[0], p.end[1], v, p.length, lim))
        else:
            assert p.centre is not None
            segs.append(S.Segment(S.ARC, v, END_DISTANCE, segment_timeout(p.length, v, lim), p.sweep,
                                  p.centre[0], p.centre[1]))
        poses.append(p.end)
        total += p.length
    return segs, poses, total


class _Nominal(NamedTuple):
    """A segment's geometry before the wire rounds it (protocol.motion reads these fields)."""

    kind: int
    speed: float
    arg: float
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


def propagate(pose: Pose, m: Move, lim: CarLimits) -> tuple[S.Segment, Pose]:
    """The segment for move `m` started at `pose`, and the pose it ends at (nominally, by protocol.motion).

    Why the sign juggling: on the wire a turning segment's `arg` is the heading change (what the car's
    executor counts), while a Move's sweep names the side of its circle; reversing on that circle
    turns the heading the other way."""
    x, y, h = pose
    v = m.speed if m.speed != 0.0 else lim.speed
    kind = m.kind.lower()
    if kind == "line":
        d = abs(m.length) * (1.0 if v >= 0 else -1.0)
        nom = _Nominal(S.LINE, v, m.end_arg, x + d * math.cos(h), y + d * math.sin(h))
        seg = S.Segment(S.LINE, v, m.end, m.timeout or segment_timeout(abs(d), v, lim), m.end_arg, nom.x, nom.y)
        return seg, motion.end_pose(nom, x, y, h)
    if kind in ("arc", "strike", "wind", "unwind"):
        return _turn(pose, m, v, kind, lim)
    if kind == "hold":
        d = m.duration if m.duration > 0 else 0.5
        return S.Segment(S.HOLD, 0.0, END_TIME if m.end == END_DISTANCE else m.end, m.timeout or d), pose
    if kind == "hook":
        end = m.end if m.end != END_DISTANCE else END_TIME
        return S.Segment(S.HOOK, float(m.arm), end, m.timeout or (m.duration or 0.3)), pose
    raise ValueError(f"unknown move kind {m.kind!r}; use line, arc, strike, wind, unwind, hold or hook")


def _turn(pose: Pose, m: Move, v: float, kind: str, lim: CarLimits) -> tuple[S.Segment, Pose]:
    """ARC / STRIKE / WIND / UNWIND of `m`: the circle on the side the Move names, travelled forward or back."""
    x, y, h = pose
    back = -1.0 if v < 0 else 1.0
    if kind in ("arc", "strike"):
        r = m.radius if m.radius > 0 else lim.turning_radius
        travel = m.sweep * back                     # heading change (reversing on an arc turns the other way)
        length = abs(m.sweep) * r
    else:
        if m.radius <= 0 or m.turns == 0:
            raise ValueError(f"{kind} needs radius > 0 and non-zero turns, got {m.radius}, {m.turns}")
        r = m.radius
        travel = m.turns * back
        length = abs(m.turns) * motion.TWO_PI * r
    code = {"arc": S.ARC, "strike": S.STRIKE, "wind": S.WIND, "unwind": S.UNWIND}[kind]
    cx, cy = motion.turn_centre(x, y, h, motion.TWO_PI * travel if code in (S.WIND, S.UNWIND) else travel, v, r)
    nom = _Nominal(code, v, travel, cx, cy, 0.0 if code == S.ARC else r)
    to = m.timeout or segment_timeout(length, v, lim)
    if code == S.STRIKE:                            # the car steers at lock; (x, y) unused, z the circle
        seg = S.Segment(S.STRIKE, v, m.end, to, travel, 0.0, 0.0, r)
        nom = nom._replace(x=0.0, y=0.0)
    else:
        seg = S.Segment(code, v, m.end, to, travel, cx, cy, nom.z)
    return seg, motion.end_pose(nom, x, y, h, r)


def compile_primitive(motion: PrimitiveMotion, robot: Pose, script_id: int, lim: CarLimits | None = None) -> Compiled:
    """u- (Dubins from `robot` to `motion.start`), then u and u+ as one script."""
    lim = lim or CarLimits()
    segs, poses, length = approach(robot, motion.start, lim)
    phases = ["u-"] * len(segs)
    pose = motion.start
    for phase, moves in (("u", motion.moves), ("u+", motion.retreat)):
        for m in moves:
            seg, pose = propagate(pose, m, lim)
            segs.append(seg)
            poses.append(pose)
            phases.append(phase)
    if not segs:
        raise ValueError(f"primitive {motion.name} compiles to an empty script")
    return Compiled(S.Script(script_id, segs, target=motion.target, role=ROLE_SOLO), tuple(poses), length, tuple(phases))


def compile_robot_motion(rm: RobotMotion, robot: Pose, script_id: int, lim: CarLimits | None = None,
                         target: int = -1, clear: Clearance | None = None) -> Compiled:
    """A planner `RobotMotion` (approach_pose + arena-frame segments): Dubins u- to the approach pose
    (keeping `clear` when given, backing off or making room first when it cannot), then its segments
    as they are (they already are the wire's segments)."""
    lim = lim or CarLimits()
    appr = (float(rm.approach_pose[0]), float(rm.approach_pose[1]), float(rm.approach_pose[2]))
    pre, robot = _straight(robot, back_off_move(robot, clear), lim)
    if not pre and clear is not None:
        pre, robot = _straight(robot, room_move(robot, appr, clear, lim.turning_radius), lim)
    segs, poses, length = approach(robot, appr, lim, clear=clear)
    segs, poses = pre + segs, [robot] * len(pre) + poses
    phases = ["u-"] * len(segs)
    end = (float(rm.end_pose[0]), float(rm.end_pose[1]), float(rm.end_pose[2]))
    for ms in rm.segments:
        segs.append(ms.segment)
        poses.append(end)     # the planner predicts only the rest pose
        phases.append(ms.phase)
    return Compiled(S.Script(script_id, segs, target=target), tuple(poses), length, tuple(phases))


def _straight(robot: Pose, d: float, lim: CarLimits) -> tuple[list[S.Segment], Pose]:
    """A straight move of `d` m (< 0 reverse; 0: none) at most 0.3 m/s, and where it ends."""
    if d == 0.0:
        return [], robot
    x, y, h = robot
    nx, ny = x + d * math.cos(h), y + d * math.sin(h)
    v = math.copysign(min(lim.speed, 0.3), d)
    return [line_to(nx, ny, v, abs(d), lim)], (nx, ny, h)


def sample_script(start: Pose, script: S.Script, step: float = 0.02, lock_radius: float = 0.233) -> np.ndarray:
    """Dense nominal (x, y, heading) samples along a script (protocol.motion), the start first."""
    return np.asarray(motion.script_samples(script, start[0], start[1], start[2], step, lock_radius), float)


def trace(start: Pose, script: S.Script, lim: CarLimits | None = None, lock_radius: float = 0.233) -> list[Pose]:
    """Nominal robot pose after each segment (protocol.motion), integrated from the segments alone.

    Why: a check that a compiled script drives where the compiler said (tests and reports)."""
    x, y, h = start
    out: list[Pose] = []
    for s in script.segments:
        x, y, h = motion.end_pose(s, x, y, h, lock_radius)
        out.append((x, y, h))
    return out

"""Compile planned primitives and MOCCT actions into motion scripts (protocol/script.py) in arena frame.

A primitive U = <u-, u, u+> (dissertation §3.3) reaches the compiler as a `PrimitiveMotion`: the
pose where the object-moving motion starts and the robot moves of u and u+, each relative to the
robot's pose when it begins. u- is the Dubins path (§3.3.1, groundstation/planning/dubins.py) from
the robot's current pose to that start pose, as LINE/ARC segments. Moves are propagated in the
arena frame because segments carry absolute end points and circle centres. MOCCT actions
(TRANSIT, TRANSFER, DOCK, pair towing, SPLIT; chapter 4) become coordinated scripts for each car.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from groundstation.planning import dubins
from protocol import script as S

if TYPE_CHECKING:
    from groundstation.planning.motion import MotionSegment, RobotMotion

Pose = tuple[float, float, float]
Point = tuple[float, float]

END_DISTANCE, END_OBJECT_STOPPED, END_DOCKED, END_UNDOCKED, END_HOOKED, END_UNHOOKED, END_TIME = range(7)
ROLE_SOLO, ROLE_ANCHOR, ROLE_FOLLOWER, ROLE_LEADER = range(4)
TWO_PI = 2.0 * math.pi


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

    kind: "line" (length m along the heading; reverse when speed < 0), "arc" (sweep rad, + CCW, on a
    circle of `radius`), "strike" (sweep at steering lock), "wind"/"unwind" (turns round a centre
    `radius` to the left for turns > 0, to the right for turns < 0), "hold" (`duration` s), "hook"
    (arm 1 / 0). `end` is the TAILBOT_END_* condition and `end_arg` its argument.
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


def _timeout(length: float, speed: float, lim: CarLimits) -> float:
    nominal = length / max(abs(speed), 1e-3)
    return min(lim.timeout_factor * nominal + lim.timeout_margin, S.MAX_TIMEOUT)


def _wrap(a: float) -> float:
    return (a + math.pi) % TWO_PI - math.pi


def approach(robot: Pose, start: Pose, lim: CarLimits, speed: float | None = None) -> tuple[list[S.Segment], list[Pose], float]:
    """u-: the shortest Dubins path robot -> start as LINE/ARC segments, their end poses, its length."""
    v = speed if speed is not None else lim.speed
    segs: list[S.Segment] = []
    poses: list[Pose] = []
    total = 0.0
    if math.dist(robot[:2], start[:2]) < 1e-3 and abs(_wrap(robot[2] - start[2])) < 1e-3:
        return segs, poses, total           # already there (dubins.pieces gives a full loop for q0 == q1)
    for p in dubins.pieces(robot, start, lim.turning_radius):
        if p.kind == "LINE":
            segs.append(S.Segment(S.LINE, v, END_DISTANCE, _timeout(p.length, v, lim), 0.0, p.end[0], p.end[1]))
        else:
            assert p.centre is not None
            segs.append(S.Segment(S.ARC, v, END_DISTANCE, _timeout(p.length, v, lim), p.sweep,
                                  p.centre[0], p.centre[1]))
        poses.append(p.end)
        total += p.length
    return segs, poses, total


def propagate(pose: Pose, m: Move, lim: CarLimits) -> tuple[S.Segment, Pose]:
    """The segment for move `m` started at `pose`, and the pose it ends at (nominally)."""
    x, y, h = pose
    v = m.speed if m.speed != 0.0 else lim.speed
    kind = m.kind.lower()
    if kind == "line":
        d = abs(m.length) * (1.0 if v >= 0 else -1.0)
        nx, ny = x + d * math.cos(h), y + d * math.sin(h)
        to = m.timeout or _timeout(abs(d), v, lim)
        return S.Segment(S.LINE, v, m.end, to, m.end_arg, nx, ny), (nx, ny, h)
    if kind in ("arc", "strike"):
        r = m.radius if m.radius > 0 else lim.turning_radius
        k = 1.0 if m.sweep >= 0 else -1.0
        cx, cy = x - k * r * math.sin(h), y + k * r * math.cos(h)
        travel = m.sweep if v >= 0 else -m.sweep              # reversing on an arc turns the other way
        nh = h + travel
        nx, ny = cx + k * r * math.sin(nh), cy - k * r * math.cos(nh)
        to = m.timeout or _timeout(abs(m.sweep) * r, v, lim)
        if kind == "arc":
            return S.Segment(S.ARC, v, m.end, to, m.sweep, cx, cy), (nx, ny, _wrap(nh))
        return S.Segment(S.STRIKE, v, m.end, to, m.sweep), (nx, ny, _wrap(nh))
    if kind in ("wind", "unwind"):
        if m.radius <= 0 or m.turns == 0:
            raise ValueError(f"{kind} needs radius > 0 and non-zero turns, got {m.radius}, {m.turns}")
        k = 1.0 if m.turns > 0 else -1.0
        cx, cy = x - k * m.radius * math.sin(h), y + k * m.radius * math.cos(h)
        nh = h + m.turns * TWO_PI
        nx, ny = cx + k * m.radius * math.sin(nh), cy - k * m.radius * math.cos(nh)
        to = m.timeout or _timeout(abs(m.turns) * TWO_PI * m.radius, v, lim)
        seg = S.Segment(S.WIND if kind == "wind" else S.UNWIND, v, m.end, to, m.turns, cx, cy, m.radius)
        return seg, (nx, ny, _wrap(nh))
    if kind == "hold":
        d = m.duration if m.duration > 0 else 0.5
        return S.Segment(S.HOLD, 0.0, END_TIME if m.end == END_DISTANCE else m.end, m.timeout or d), pose
    if kind == "hook":
        end = m.end if m.end != END_DISTANCE else END_TIME
        return S.Segment(S.HOOK, float(m.arm), end, m.timeout or (m.duration or 0.3)), pose
    raise ValueError(f"unknown move kind {m.kind!r}; use line, arc, strike, wind, unwind, hold or hook")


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


# --- MOCCT actions (chapter 4) -------------------------------------------------------------------

@dataclass(frozen=True)
class TowGeometry:
    """Hook/tow/unhook and docking geometry (metres, turns)."""

    wind_radius: float = 0.20
    wind_turns: float = 1.0
    tail_length: float = 0.70
    dock_radius: float = 0.40
    pair_offset: float = 0.40        # lateral spacing of the follower behind the leader while towing
    split_distance: float = 0.50


def _heading_to(a: Point, b: Point) -> float:
    return math.atan2(b[1] - a[1], b[0] - a[0])


def transit(robot: Pose, site: Point, script_id: int, lim: CarLimits | None = None,
            heading: float | None = None) -> Compiled:
    """TRANSIT: drive (Dubins) to `site`, arriving along the straight line from where the car is."""
    lim = lim or CarLimits()
    h = heading if heading is not None else _heading_to(robot[:2], site)
    segs, poses, length = approach(robot, (site[0], site[1], h), lim)
    if not segs:
        segs, poses = [S.Segment(S.HOLD, 0.0, END_TIME, 0.1)], [robot]
    return Compiled(S.Script(script_id, segs), tuple(poses), length, ("transit",) * len(segs))


def transfer(robot: Pose, bundle: Point, goal: Point, script_id: int, lim: CarLimits | None = None,
             geo: TowGeometry | None = None, target: int = -1) -> Compiled:
    """TRANSFER by one car: hook (WIND round the bundle), tow to `goal`, unhook (UNWIND) and back off."""
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    r = geo.wind_radius
    # enter the wind circle tangentially, the bundle on the left, heading across the approach line
    a = _heading_to(robot[:2], bundle)
    h = a - math.pi / 2                          # bundle is to the left when heading a - 90 deg
    start = (bundle[0] - r * math.cos(h + math.pi / 2), bundle[1] - r * math.sin(h + math.pi / 2), h)
    segs, poses, length = approach(robot, start, lim)
    phases = ["u-"] * len(segs)
    pose: Pose = start
    moves = [Move("hook", arm=1), Move("wind", radius=r, turns=geo.wind_turns, end=END_HOOKED)]
    for m in moves:
        seg, pose = propagate(pose, m, lim)
        segs.append(seg)
        poses.append(pose)
        phases.append("hook")
    # tow: the bundle trails about one tail length behind; stop when it is over the goal
    d = math.dist(bundle, goal)
    th = _heading_to(bundle, goal)
    reach = d + geo.tail_length * 0.5
    tow_end = (bundle[0] + reach * math.cos(th), bundle[1] + reach * math.sin(th), th)
    tow, tposes, tlen = approach(pose, tow_end, lim)
    segs += tow
    poses += tposes
    phases += ["tow"] * len(tow)
    pose = tposes[-1] if tposes else pose
    # unhook: release the buckle, circle the (now delivered) bundle the other way until the tail is free
    seg, pose = propagate(pose, Move("hook", arm=0), lim)
    segs.append(seg)
    poses.append(pose)
    to = _timeout(abs(geo.wind_turns) * TWO_PI * r, lim.speed, lim)
    segs.append(S.Segment(S.UNWIND, lim.speed, END_UNHOOKED, to, -geo.wind_turns, goal[0], goal[1], r))
    poses.append(pose)
    seg, pose = propagate(pose, Move("line", length=0.2), lim)
    segs.append(seg)
    poses.append(pose)
    phases += ["unhook"] * 3
    return Compiled(S.Script(script_id, segs, target=target), tuple(poses), length + tlen, tuple(phases))


def dock(anchor: Pose, follower: Pose, ids: tuple[int, int], sysids: tuple[int, int],
         lim: CarLimits | None = None, geo: TowGeometry | None = None, timeout: float = 30.0) -> dict[str, Compiled]:
    """DOCK: the anchor holds until docked; the follower drives next to it and circles it until docked."""
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    a_seg = S.Segment(S.DOCK, 0.0, END_DOCKED, timeout, 0.0, follower[0], follower[1], float(sysids[1]))
    anchor_c = Compiled(S.Script(ids[0], [a_seg], role=ROLE_ANCHOR), (anchor,), 0.0, ("dock",))
    h = _heading_to(follower[:2], anchor[:2])
    start = (anchor[0] - geo.dock_radius * math.cos(h), anchor[1] - geo.dock_radius * math.sin(h), h + math.pi / 2)
    segs, poses, length = approach(follower, start, lim)
    segs.append(S.Segment(S.DOCK, lim.speed, END_DOCKED, timeout, 1.0, anchor[0], anchor[1], float(sysids[0])))
    poses.append(start)
    follower_c = Compiled(S.Script(ids[1], segs, role=ROLE_FOLLOWER), tuple(poses), length,
                          ("u-",) * (len(segs) - 1) + ("dock",))
    return {"anchor": anchor_c, "follower": follower_c}


def pair_tow(leader: Pose, goal: Point, ids: tuple[int, int], leader_sysid: int,
             lim: CarLimits | None = None, geo: TowGeometry | None = None) -> dict[str, Compiled]:
    """Pair towing: both docked cars run PAIR to `goal`; the follower keeps `pair_offset` to the side."""
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    d = math.dist(leader[:2], goal)
    to = _timeout(d, lim.speed, lim) + 5.0
    th = _heading_to(leader[:2], goal)
    out = {}
    for role, sid, off, rl in (("leader", ids[0], 0.0, ROLE_LEADER),
                               ("follower", ids[1], geo.pair_offset, ROLE_FOLLOWER)):
        seg = S.Segment(S.PAIR, lim.speed, END_DISTANCE, to, float(leader_sysid), goal[0], goal[1], off)
        end = (goal[0] - off * math.sin(th), goal[1] + off * math.cos(th), th)
        out[role] = Compiled(S.Script(sid, [seg], role=rl), (end,), d, ("pair",))
    return out


def split(hold: Pose, drive: Pose, ids: tuple[int, int], lim: CarLimits | None = None,
          geo: TowGeometry | None = None) -> dict[str, Compiled]:
    """SPLIT: one car holds, the other drives `split_distance` away until undocked."""
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    to = _timeout(geo.split_distance, lim.speed, lim)
    h = S.Segment(S.SPLIT, 0.0, END_UNDOCKED, to, 0.0, z=geo.split_distance)
    d = S.Segment(S.SPLIT, lim.speed, END_UNDOCKED, to, 1.0, z=geo.split_distance)
    end = (drive[0] + geo.split_distance * math.cos(drive[2]), drive[1] + geo.split_distance * math.sin(drive[2]),
           drive[2])
    return {"hold": Compiled(S.Script(ids[0], [h], role=ROLE_ANCHOR), (hold,), 0.0, ("split",)),
            "drive": Compiled(S.Script(ids[1], [d], role=ROLE_FOLLOWER), (end,), geo.split_distance, ("split",))}


def trace(start: Pose, script: S.Script, lim: CarLimits | None = None, step: float = 0.01) -> list[Pose]:
    """Nominal robot poses after each LINE/ARC/WIND segment, integrated from the segments alone.

    Why: an independent check that a compiled script drives where the compiler said (tests and
    reports); LINE heads straight for its end point, ARC and WIND turn about their centres.
    """
    lim = lim or CarLimits()
    x, y, h = start
    out = []
    for s in script.segments:
        if s.kind == S.LINE:
            nh = math.atan2(s.y - y, s.x - x) if math.hypot(s.x - x, s.y - y) > 1e-9 else h
            x, y = s.x, s.y
            h = nh if s.speed >= 0 else _wrap(nh + math.pi)
        elif s.kind in (S.ARC, S.WIND, S.UNWIND):
            sweep = s.arg if s.kind == S.ARC else s.arg * TWO_PI
            a = math.atan2(y - s.y, x - s.x) + sweep
            r = math.hypot(x - s.x, y - s.y)
            x, y = s.x + r * math.cos(a), s.y + r * math.sin(a)
            h = _wrap(h + sweep)
        out.append((x, y, h))
    return out


# --- adapter for groundstation/planning/motion.py ------------------------------------------------

def segment_from_motion(seg: MotionSegment) -> S.Segment:
    """One planning `MotionSegment` (arena frame, named kind/end) as a protocol Segment."""
    kind = str(seg.kind).upper()
    end = S.END_NAMES.index(str(seg.end).upper())
    speed, timeout = float(seg.speed), float(seg.timeout)
    x, y = float(getattr(seg, "x", 0.0)), float(getattr(seg, "y", 0.0))
    sweep, radius = float(getattr(seg, "sweep", 0.0)), float(getattr(seg, "radius", 0.0))
    end_arg = float(getattr(seg, "end_arg", 0.0))
    if kind == "LINE":
        return S.Segment(S.LINE, speed, end, timeout, end_arg, x, y)
    if kind == "ARC":
        return S.Segment(S.ARC, speed, end, timeout, sweep, x, y)
    if kind == "STRIKE":
        return S.Segment(S.STRIKE, speed, end, timeout, sweep, x, y, radius)
    if kind in ("WIND", "UNWIND"):
        return S.Segment(S.WIND if kind == "WIND" else S.UNWIND, speed, end, timeout, sweep, x, y, radius)
    if kind == "HOOK":
        return S.Segment(S.HOOK, 1.0 if speed else 0.0, end if end != END_DISTANCE else END_TIME, timeout)
    if kind == "HOLD":
        return S.Segment(S.HOLD, 0.0, end if end != END_DISTANCE else END_TIME, timeout)
    raise ValueError(f"planner segment kind {kind!r} has no motion-script equivalent")


def compile_robot_motion(rm: RobotMotion, robot: Pose, script_id: int, lim: CarLimits | None = None,
                         target: int = -1) -> Compiled:
    """A planner `RobotMotion` (approach_pose + arena-frame segments): Dubins u- to the approach pose,
    then its segments as they are."""
    lim = lim or CarLimits()
    appr = tuple(float(v) for v in rm.approach_pose)
    segs, poses, length = approach(robot, (appr[0], appr[1], appr[2]), lim)
    phases = ["u-"] * len(segs)
    end = tuple(float(v) for v in rm.end_pose)
    for ms in rm.segments:
        segs.append(segment_from_motion(ms))
        poses.append((end[0], end[1], end[2]))     # the planner predicts only the rest pose
        phases.append(str(getattr(ms, "phase", "u")))
    return Compiled(S.Script(script_id, segs, target=target), tuple(poses), length, tuple(phases))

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
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from groundstation.planning import dubins
from protocol import messages as M
from protocol import script as S

if TYPE_CHECKING:
    from groundstation.planning.motion import MotionSegment, RobotMotion

Pose = tuple[float, float, float]
Point = tuple[float, float]

END_DISTANCE, END_OBJECT_STOPPED, END_DOCKED = M.TAILBOT_END_DISTANCE, M.TAILBOT_END_OBJECT_STOPPED, M.TAILBOT_END_DOCKED
END_UNDOCKED, END_HOOKED, END_UNHOOKED, END_TIME = (M.TAILBOT_END_UNDOCKED, M.TAILBOT_END_HOOKED,
                                                    M.TAILBOT_END_UNHOOKED, M.TAILBOT_END_TIME)
ROLE_SOLO, ROLE_ANCHOR, ROLE_FOLLOWER, ROLE_LEADER = (M.TAILBOT_ROLE_SOLO, M.TAILBOT_ROLE_ANCHOR,
                                                      M.TAILBOT_ROLE_FOLLOWER, M.TAILBOT_ROLE_LEADER)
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


def approach(robot: Pose, start: Pose, lim: CarLimits, speed: float | None = None,
             clear: Clearance | None = None) -> tuple[list[S.Segment], list[Pose], float]:
    """u-: the shortest Dubins path robot -> start (that keeps `clear`, when given) as LINE/ARC segments,
    their end poses, its length."""
    v = speed if speed is not None else lim.speed
    segs: list[S.Segment] = []
    poses: list[Pose] = []
    total = 0.0
    if math.dist(robot[:2], start[:2]) < 1e-3 and abs(_wrap(robot[2] - start[2])) < 1e-3:
        return segs, poses, total           # already there (dubins.pieces gives a full loop for q0 == q1)
    ps = dubins.pieces(robot, start, lim.turning_radius) if clear is None else clear_pieces(
        robot, start, lim.turning_radius, clear)
    for p in ps:
        if p.kind == "LINE":
            segs.append(S.Segment(S.LINE, v, END_DISTANCE, _timeout(p.length, v, lim), 0.0, p.end[0], p.end[1]))
        else:
            assert p.centre is not None
            segs.append(S.Segment(S.ARC, v, END_DISTANCE, _timeout(p.length, v, lim), p.sweep,
                                  p.centre[0], p.centre[1]))
        poses.append(p.end)
        total += p.length
    return segs, poses, total


@dataclass(frozen=True)
class Clearance:
    """Where u- may drive: inside the arena (half sizes, minus `margin`) and clear of the discs `avoid`.

    Why: the shortest Dubins path often runs into a wall or over another object; the other five
    words are tried, shortest first, and the first one that keeps clear is used.
    """

    half_size: tuple[float, float] = (math.inf, math.inf)
    margin: float = 0.25
    avoid: tuple[tuple[float, float, float], ...] = ()     # (x, y, clearance radius)
    obstacles: tuple[tuple[Point, ...], ...] = ()           # static polygons (arena.obstacles), kept ...
    obstacle_margin: float = 0.2                            # ... this far from (car half length + slack)
    contact: float = 0.16       # m from a disc's centre where the car body touches it (object 7.5 cm + half a car)
    final_turn: int = 0         # +1 / -1: prefer words whose last arc turns left / right (0: any)
    final_turn_penalty: float = 3.0    # m of extra length a word with the wrong last turn counts as
    # ... and the intrusion it counts as: a right-turning word that brushes an avoid disc (not the car-body
    # contact zone, not the fence, both x100) beats a clear one that lays the chain on the wrong side,
    # which throws the strike into its other mode (20 cm lateral; calibration/README.md "Model A/B")
    final_turn_intrusion: float = 1.0

    def wrong_turn(self, types: np.ndarray, seg: np.ndarray, rho: float) -> bool:
        """True when the word's last arc (> 1 cm) turns against `final_turn`.

        Why: a chain dragged straight by one end straightens like a tractrix (its lateral offset
        decays as exp(-s / L)), so after a lead-in of about its length it still trails on the inside
        of the last turn; fixing that side makes a strike repeatable (calibration/README.md)."""
        if self.final_turn == 0:
            return False
        for k, ell in zip(types[::-1], seg[::-1], strict=True):
            if k != 0 and ell * rho > 0.01:
                return int(k) != self.final_turn
        return False

    def cost(self, pts: np.ndarray) -> float:
        """0 when every sampled point keeps clear; otherwise the summed depth of intrusion (fence x 100)."""
        hx, hy = self.half_size[0] - self.margin, self.half_size[1] - self.margin
        # leaving the fence stops the car (geofence failsafe), brushing an object only nudges it
        bad = 100.0 * (np.maximum(np.abs(pts[:, 0]) - hx, 0.0).sum() + np.maximum(np.abs(pts[:, 1]) - hy, 0.0).sum())
        for x, y, r in self.avoid:
            d = np.hypot(pts[:, 0] - x, pts[:, 1] - y)
            bad += np.maximum(r - d, 0.0).sum()
            # driving *into* it pushes the object along (metres, not a nudge): weigh it like a wall
            bad += 100.0 * np.maximum(min(self.contact, r) - d, 0.0).sum()
        for poly in self.obstacles:             # driving into a block stalls the car: weigh it like the fence
            d = polygon_distance(pts, poly)
            bad += 100.0 * np.maximum(self.obstacle_margin - d, 0.0).sum()
        return float(bad)


def polygon_distance(pts: np.ndarray, poly: tuple[Point, ...]) -> np.ndarray:
    """Signed distance of each point to a polygon's boundary (negative inside)."""
    pts = np.asarray(pts, float)[:, :2]
    v = np.asarray(poly, float)
    a, b = v, np.roll(v, -1, axis=0)
    ab = b - a
    t = np.clip(((pts[:, None, :] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    near = a[None] + t[..., None] * ab[None]
    dist = np.hypot(*(pts[:, None, :] - near).transpose(2, 0, 1)).min(1)
    # even-odd rule for inside
    x, y = pts[:, 0:1], pts[:, 1:2]
    cond = (a[None, :, 1] > y) != (b[None, :, 1] > y)
    xint = a[None, :, 0] + (y - a[None, :, 1]) * ab[None, :, 0] / np.where(ab[None, :, 1] == 0, 1e-12, ab[None, :, 1])
    inside = (cond & (x < xint)).sum(1) % 2 == 1
    return np.where(inside, -dist, dist)


def _word_pieces(q0: Pose, types: np.ndarray, seg: np.ndarray, rho: float) -> list[dubins.Piece]:
    x, y, h = q0
    out: list[dubins.Piece] = []
    for i in range(3):
        ell, k = float(seg[i]), int(types[i])
        nx, ny, nh = (float(v) for v in dubins._advance(np.array(x), np.array(y), np.array(h), np.array(k), ell, rho))
        if ell * rho > 1e-9:
            if k == 0:
                out.append(dubins.Piece("LINE", ell * rho, (x, y, h % TWO_PI), (nx, ny, nh % TWO_PI)))
            else:
                cx, cy = x - k * rho * math.sin(h), y + k * rho * math.cos(h)
                out.append(dubins.Piece("ARC", ell * rho, (x, y, h % TWO_PI), (nx, ny, nh % TWO_PI), (cx, cy),
                                        k * ell))
        x, y, h = nx, ny, nh
    return out


def clear_pieces(robot: Pose, start: Pose, rho: float, clear: Clearance) -> list[dubins.Piece]:
    """The shortest Dubins word robot -> start that keeps clear (else the one intruding least)."""
    return clear_path(robot, start, rho, clear)[0]


def clear_path(robot: Pose, start: Pose, rho: float, clear: Clearance,
               exempt_own: bool = True) -> tuple[list[dubins.Piece], float, float]:
    """`clear_pieces` plus how deep the chosen path intrudes (0 = clear) and its length.

    Discs that already hold the car's start are ignored (it has to drive out of them anyway) unless
    `exempt_own` is False (comparing starts: one inside a disc must not look better for it)."""
    pieces, _, bad, total = _choose_word(robot, start, rho, clear, exempt_own)
    return pieces, bad, total


def _choose_word(robot: Pose, start: Pose, rho: float, clear: Clearance,
                 exempt_own: bool = True) -> tuple[list[dubins.Piece], float, float, float]:
    """(pieces, score, intrusion, length) of the best word: lowest score = intrusion plus
    `final_turn_intrusion` when its last arc turns the wrong way, then shortest ranked length."""
    own = tuple(d for d in clear.avoid if math.hypot(robot[0] - d[0], robot[1] - d[1]) < d[2])
    if own and exempt_own:
        clear = replace(clear, avoid=tuple(d for d in clear.avoid if d not in own))
    words = dubins.all_words(np.asarray(robot, float), np.asarray(start, float), rho)[:, 0, :]   # (6, 3)
    best: tuple[float, float, float, int, float] | None = None   # (score, ranked length, length, word, intrusion)
    for w in np.argsort(words.sum(axis=1)):
        if not np.all(np.isfinite(words[w])):
            continue
        total = float(words[w].sum()) * rho
        wrong = clear.wrong_turn(dubins.WORD_TYPES[w], words[w], rho)
        ranked = total + (clear.final_turn_penalty if wrong else 0.0)
        if best is not None and best[0] == 0.0 and ranked >= best[1]:
            continue
        paths = dubins.DubinsPaths(np.asarray(robot, float)[None], rho, np.array([w]), words[w][None],
                                   np.array([total]))
        pts = dubins.sample_poses(paths, max(8, int(total / 0.05)))[0]
        bad = clear.cost(pts)
        score = bad + (clear.final_turn_intrusion if wrong else 0.0)
        if best is None or (score, ranked) < best[:2]:
            best = (score, ranked, total, int(w), bad)
    assert best is not None
    return _word_pieces(robot, dubins.WORD_TYPES[best[3]], words[best[3]], rho), best[0], best[4], best[2]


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
    split_distance: float = 0.50     # split(): SPLIT-segment drive distance (firmware recipe, unused by the HIL)
    split_speed: float = 0.3         # split_run(): the drive car reverses at this speed ...
    split_reach: float = 1.6         # ... at most this far until the magnets part (END_UNDOCKED) ...
    split_after: float = 0.3         # ... then this much further (ends apart past the re-arm distance)
    # hook / tow / release (hil/README "Hook"): measured in the HIL world
    lock_radius: float = 0.233       # turning radius at steering lock
    hook_extra: float = 1.0          # rad of circling beyond one turn until the end buckles
    wind_margin: float = 0.5         # extra turns allowed before the wind segment times out
    lead_in: float = 0.6             # straight drive onto the wind circle (tail straight behind)
    tow_lag: float = 0.33            # the hooked bundle trails this far behind the car (0.70 m tail) ...
    tow_lag_per_m: float = 0.73      # ... plus this much per metre of extra tail (0.55 m for a 1 m tail)
    tow_speed: float = 0.4
    release_speed: float = 0.2
    release_back: float = 0.2        # reverse after disarming: the buckle opens (hall 0)
    unwind_speed: float = 0.3
    drive_off: float = 0.6
    deliver_offset: float = 0.13     # two deliveries into one goal land this far either side of its centre
    # docking and pair sweep (hil/README "Dock", "Pair tow", "Split")
    dock_clear: float = 0.8          # anchor car to the cluster's near edge
    dock_ahead: float = 0.3          # follower starts this far ahead of the anchor ...
    dock_side: float = 0.2           # ... and runs this far to its left along its tail, facing the other way
    dock_side_start: float = 0.60    # it starts further out (its own tail clear of the anchor's) and converges
    dock_past: float = 0.4           # follower runs this far past the anchor's tail end
    dock_back: float = 1.5           # return leg length allowed until the magnets join
    dock_speed: float = 0.3
    straighten: float = 1.2          # the anchor's final straight run (its tail lies straight)
    wall_margin: float = 0.45        # docking manoeuvre keeps this far inside the walls
    max_spread: float = 0.75         # half the cars' spacing while sweeping <= this * (tail + 0.11)
    pass_clear: float = 0.2          # car centre to the cluster's side while passing it
    spread_before: float = 0.1       # cars are fully spread this far before the cluster's near edge
    close_half: float = 0.3          # half the cars' spacing at the goal (bunches the cluster)
    apex_pack: float = 0.45          # the bunched cluster's centre sits this far inside the apex
    pair_speed: float = 0.3
    entry_gap: float = 0.7           # the formation ends this far before the cluster's near edge
    formation_radius: float = 0.55   # midline turning radius of the docked pair (inner car >= lock)
    dock_keep: float = 0.4           # docking footprint keeps this far from every object
    goal_run: float = 0.8            # the loaded pair's straight run into the goal
    formation_slack: float = 0.25    # extra fence margin for the pair's midline (tracking overshoot)
    straight_cone: float = 0.7       # rad: the goal this close to the sweep's heading is run at without a turn
    apex_wall: float = 0.2           # the V of chain behind the entering pair keeps this far off the walls
    formation_keep: float = 0.8      # the docked pair's midline keeps this far from objects it must not sweep


def _heading_to(a: Point, b: Point) -> float:
    return math.atan2(b[1] - a[1], b[0] - a[0])


def transit(robot: Pose, site: Point, script_id: int, lim: CarLimits | None = None,
            heading: float | None = None, clear: Clearance | None = None) -> Compiled:
    """TRANSIT: drive (Dubins) to `site`, arriving along the straight line from where the car is."""
    lim = lim or CarLimits()
    h = heading if heading is not None else _heading_to(robot[:2], site)
    segs, poses, length = approach(robot, (site[0], site[1], h), lim, clear=clear)
    if not segs:
        segs, poses = [S.Segment(S.HOLD, 0.0, END_TIME, 0.1)], [robot]
    return Compiled(S.Script(script_id, segs), tuple(poses), length, ("transit",) * len(segs))


def _seg_pose(segs: list[S.Segment], poses: list[Pose], phases: list[str], pose: Pose, m: Move,
              lim: CarLimits, phase: str) -> Pose:
    seg, pose = propagate(pose, m, lim)
    segs.append(seg)
    poses.append(pose)
    phases.append(phase)
    return pose


def transfer(robot: Pose, bundle: Point, goal: Point, script_id: int, lim: CarLimits | None = None,
             geo: TowGeometry | None = None, target: int = -1, clear: Clearance | None = None) -> Compiled:
    """TRANSFER by one car (hil/README "Hook" recipe): hook, tow to `goal`, unhook and drive off.

    u-: Dubins to a point `lead_in` before the wind circle, then straight onto it (the tail lies
    straight behind the car). Hook: arm, circle the bundle CCW at `wind_radius` until the end buckles
    (END_HOOKED; about 2 pi + 1 rad). The entry angle is chosen so the car faces the goal after that
    much circling. Tow: straight for the point `tow_lag` beyond the goal (the bundle trails that far
    behind the car). Unhook: disarm, reverse, half a circle at lock against the winding, drive off.
    """
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    r = geo.wind_radius
    th = _heading_to(bundle, goal) if math.dist(bundle, goal) > 1e-6 else robot[2]
    wrap_angle = TWO_PI + geo.hook_extra
    phi0 = th - math.pi / 2 - geo.hook_extra           # start angle on the circle (CCW winding)
    if clear is not None:                               # keep u- off the bundle too
        clear = replace(clear, avoid=clear.avoid + ((bundle[0], bundle[1], r + 0.1),))
    best: tuple[float, float, float] | None = None
    for k in (0, 1, -1, 2, -2, 3, -3, 4, -4, 5, -5, 6):   # turn the entry until u- and the lead-in keep clear
        phi = phi0 + k * math.pi / 6
        h = phi + math.pi / 2
        start = (bundle[0] + r * math.cos(phi), bundle[1] + r * math.sin(phi), _wrap(h))
        pre = (start[0] - geo.lead_in * math.cos(h), start[1] - geo.lead_in * math.sin(h), start[2])
        if clear is None:
            break
        _, bad, total = clear_path(robot, pre, lim.turning_radius, clear)
        lead = np.linspace(pre[:2], start[:2], 8)
        bad += clear.cost(lead[:-2])           # the last points touch the bundle disc by design
        key = (bad, total + 0.5 * abs(k))
        if best is None or key < best[:2]:
            best = (key[0], key[1], phi)
        if bad == 0.0:
            break
    if best is not None:
        phi = best[2]
        h = phi + math.pi / 2
        start = (bundle[0] + r * math.cos(phi), bundle[1] + r * math.sin(phi), _wrap(h))
        pre = (start[0] - geo.lead_in * math.cos(h), start[1] - geo.lead_in * math.sin(h), start[2])
    segs, poses, length = approach(robot, pre, lim, clear=clear)
    phases = ["u-"] * len(segs)
    segs.append(S.Segment(S.LINE, lim.speed, END_DISTANCE, _timeout(geo.lead_in, lim.speed, lim), 0.0,
                          start[0], start[1]))
    poses.append(start)
    phases.append("u-")
    length += geo.lead_in
    pose: Pose = _seg_pose(segs, poses, phases, start, Move("hook", arm=1), lim, "hook")
    turns = wrap_angle / TWO_PI + geo.wind_margin
    to = _timeout(turns * TWO_PI * r, lim.speed, lim)
    segs.append(S.Segment(S.WIND, lim.speed, END_HOOKED, to, turns, bundle[0], bundle[1], r))
    pose = (bundle[0] + r * math.cos(phi + geo.hook_extra), bundle[1] + r * math.sin(phi + geo.hook_extra), _wrap(th))
    poses.append(pose)
    phases.append("hook")
    d = math.dist(pose[:2], goal)
    tdir = _heading_to(pose[:2], goal) if d > 1e-6 else th
    lag = max(0.1, geo.tow_lag + geo.tow_lag_per_m * (geo.tail_length - 0.70))
    tow_end = (goal[0] + lag * math.cos(tdir), goal[1] + lag * math.sin(tdir), tdir)
    tow_len = d + lag
    segs.append(S.Segment(S.LINE, geo.tow_speed, END_DISTANCE, _timeout(tow_len, geo.tow_speed, lim), 0.0,
                          tow_end[0], tow_end[1]))
    poses.append(tow_end)
    phases.append("tow")
    pose = _seg_pose(segs, poses, phases, tow_end, Move("hook", arm=0), lim, "unhook")
    pose = _seg_pose(segs, poses, phases, pose, Move("line", speed=-geo.release_speed, length=geo.release_back),
                     lim, "unhook")
    pose = _seg_pose(segs, poses, phases, pose, Move("arc", speed=geo.unwind_speed, sweep=-math.pi,
                                                     radius=geo.lock_radius), lim, "unhook")
    # drive off until the tail end is well clear of the delivered bundle (a tail left lying against it
    # catches it on the car's next turn), but not out of the fence
    off = max(geo.drive_off, geo.tail_length + 0.4)
    if clear is not None:
        for d in np.linspace(off, geo.drive_off, 6):
            off = float(d)
            end = (pose[0] + off * math.cos(pose[2]), pose[1] + off * math.sin(pose[2]))
            if replace(clear, avoid=()).cost(np.array([end])) == 0.0:
                break
    pose = _seg_pose(segs, poses, phases, pose, Move("line", length=float(off)), lim, "unhook")
    return Compiled(S.Script(script_id, segs, target=target), tuple(poses), length + tow_len, tuple(phases))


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


@dataclass(frozen=True)
class PairSweep:
    """How a docked pair moves a cluster (hil/README "Dock" and "Pair tow" recipes), in arena frame.

    The anchor waits with its tail straight behind it, `dock_clear` upstream of the cluster on the
    cluster's axis towards the goal; the follower runs past it along the tail, turns round the tail
    end and comes back until the magnets join (a V of chain behind both cars, both facing the goal).
    Then both cars spread to either side of the cluster, drive past it (the chain's apex scoops the
    cluster) and close in again near the goal so the objects bunch in the apex.
    """

    heading: float
    anchor: Pose
    follower_start: Pose
    follower_run: tuple[Point, Point, Point]       # end of the run, turn centre, end of the return leg
    spread: tuple[Point, Point]                    # (anchor car, follower car) waypoints beside the cluster
    final: tuple[Point, Point]                     # where each car stops near the goal
    past: tuple[Point, Point] = ((0.0, 0.0), (0.0, 0.0))   # cars abreast just past the cluster
    entry: Pose = (0.0, 0.0, 0.0)                  # the pair's midpoint where the sweep starts
    goal: Point = (0.0, 0.0)
    free_turn: bool = False        # turned off the goal line (near a wall): `goal_lead` may also run straight on


def pair_sweep(points: list[Point], goal: Point, tail_length: float, object_radius: float,
               geo: TowGeometry | None = None, arena_half: tuple[float, float] | None = None,
               cars: tuple[Pose, Pose] | None = None, others: tuple[Point, ...] = (),
               free_dock: bool = False, keep_off: tuple[Point, ...] = ()) -> PairSweep:
    """The dock + sweep geometry for a cluster of objects at `points` to `goal`.

    The sweep heads for the goal when the V of chain behind the pair fits inside the arena that way;
    otherwise the heading is turned (up to 120 degrees either way) until it fits, and the cars turn for
    the goal once they are past the cluster. With `cars` the docking spot is searched in free space
    (clear of `points` and `others`) near the cars when `free_dock`, and the docked pair drives to the
    sweep's entry in formation; otherwise the pair docks just upstream of the cluster.
    """
    geo = geo or TowGeometry()
    ranked = sweep_candidates(points, goal, tail_length, object_radius, geo, arena_half, free_dock)
    sw = ranked[0][1]
    if free_dock and cars is not None and arena_half is not None:
        anchor = choose_dock(cars, sw.entry, tuple(points) + tuple(others), arena_half, tail_length, geo,
                             tuple(keep_off))
        f_start, run = _dock_frame(anchor, tail_length, geo)
        sw = replace(sw, anchor=anchor, follower_start=f_start, follower_run=run)
    return sw


def sweep_candidates(points: list[Point], goal: Point, tail_length: float, object_radius: float,
                     geo: TowGeometry, arena_half: tuple[float, float] | None = None,
                     free_dock: bool = False) -> list[tuple[float, PairSweep]]:
    """Sweeps at headings turned 0, +-10, ... +-120 degrees from the goal direction (a cluster near a
    wall is swept along or away from it and the loaded pair turns for the goal), as (how far the
    manoeuvre leaves the fence box, sweep): those that fit with room to run on straight past the cluster
    first (in that order), then those whose real turn for the goal fits, then the rest."""
    if not points:
        raise ValueError("pair transfer needs at least one object position")
    cx = sum(p[0] for p in points) / len(points)
    cy = sum(p[1] for p in points) / len(points)
    th0 = _heading_to((cx, cy), goal) if math.dist((cx, cy), goal) > 1e-6 else 0.0
    fit: list[tuple[float, PairSweep]] = []
    loose: list[tuple[float, PairSweep]] = []
    rest: list[tuple[float, PairSweep]] = []
    half = arena_half or (math.inf, math.inf)
    lim_x, lim_y = half[0] - geo.wall_margin, half[1] - geo.wall_margin

    def beyond(pts: list[Point]) -> float:
        return max(max(abs(x) - lim_x, abs(y) - lim_y) for x, y in pts)

    for k in (0, 1, -1, 2, -2, 3, -3, 4, -4, 5, -5, 6, -6, 7, -7, 8, -8, 9, -9, 10, -10, 11, -11, 12, -12):
        sw = _sweep_at(points, (cx, cy), goal, th0 + k * math.radians(10.0), tail_length, object_radius, geo)
        if arena_half is None:
            return [(0.0, sw)]
        e = sw.entry
        apex = _back(e, tail_length + 0.11 + 0.2)
        pmid = ((sw.past[0][0] + sw.past[1][0]) / 2, (sw.past[0][1] + sw.past[1][1]) / 2)
        ahead = geo.formation_radius + geo.close_half + geo.formation_slack
        turn_room = (pmid[0] + ahead * math.cos(sw.heading), pmid[1] + ahead * math.sin(sw.heading))
        base = [e[:2], *sw.spread, *sw.past]
        if not free_dock:
            base += [sw.anchor[:2], _back(sw.anchor, geo.straighten), sw.follower_start[:2], *sw.follower_run]
        # strict first: the whole V (apex included) and a straight run-on past the cluster inside the fence
        if abs(k) <= 8 and beyond(base + [apex, turn_room]) <= 0.0:
            fit.append((0.0, sw))
            continue
        # else measured as driven: the loaded pair's real turn for the goal must keep inside the fence,
        # and the chain's apex only has to stay off the walls (the fence bounds the cars, not their tails)
        sw = replace(sw, free_turn=True)
        out = beyond(base + _turn_points(sw, geo, arena_half))
        out = max(out, abs(apex[0]) - arena_half[0] + geo.apex_wall, abs(apex[1]) - arena_half[1] + geo.apex_wall)
        (loose if out <= 0.0 else rest).append((max(out, 0.0), sw))
    return fit + loose + sorted(rest, key=lambda t: t[0])


def _turn_points(sw: PairSweep, geo: TowGeometry, arena_half: tuple[float, float]) -> list[Point]:
    """Where the outer car runs on the loaded pair's turn for the goal (`goal_lead`): the midline
    samples pushed out by half the cars' spacing plus the tracking slack."""
    lead = goal_lead(sw, geo, Clearance(arena_half, margin=geo.wall_margin))
    pm = ((sw.past[0][0] + sw.past[1][0]) / 2, (sw.past[0][1] + sw.past[1][1]) / 2, sw.heading)
    if math.dist(pm[:2], lead[:2]) < 1e-6:       # no turn: the run goes straight on through the goal
        q = np.linspace((*pm[:2], 0.0), (*sw.goal, 0.0), 16)
    else:
        paths = dubins.shortest(np.asarray(pm, float)[None], np.asarray(lead, float)[None], geo.formation_radius)
        q = dubins.sample_poses(paths, 32)[0]
    grow = (2 * geo.lock_radius - geo.dock_side) / 2 + geo.formation_slack
    out: list[Point] = []
    for x, y, _ in q:            # push each sample outwards (towards the nearer wall) by `grow`
        out.append((x + math.copysign(grow, x), y + math.copysign(grow, y)))
    return out


def _back(p: Pose, d: float) -> Point:
    return (p[0] - d * math.cos(p[2]), p[1] - d * math.sin(p[2]))


def _dock_frame(anchor: Pose, tail_length: float, geo: TowGeometry) -> tuple[Pose, tuple[Point, Point, Point]]:
    """Follower start and run (run end, turn centre, end of the return leg) for an anchor pose."""
    th = anchor[2]
    u, n = (math.cos(th), math.sin(th)), (-math.sin(th), math.cos(th))

    def at(along: float, side: float) -> Point:
        return (anchor[0] + along * u[0] + side * n[0], anchor[1] + along * u[1] + side * n[1])

    f_start = (*at(geo.dock_ahead, geo.dock_side_start), _wrap(th + math.pi))
    run = -(tail_length + 0.11 + geo.dock_past)
    return f_start, (at(run, geo.dock_side), at(run, geo.dock_side - geo.lock_radius),
                     at(run + geo.dock_back, geo.dock_side - 2 * geo.lock_radius))


def dock_footprint(anchor: Pose, tail_length: float, geo: TowGeometry) -> np.ndarray:
    """Points the docking manoeuvre sweeps (both cars' lead-ins, the anchor's tail, the run and turn)."""
    f, (run_end, centre, back) = _dock_frame(anchor, tail_length, geo)
    segs = [(_back(anchor, geo.straighten), anchor[:2]), (_back(f, geo.straighten), f[:2]), (f[:2], run_end),
            (anchor[:2], _back(anchor, tail_length + 0.11)), (centre, back)]
    pts = [np.linspace(a, b, 12) for a, b in segs]
    ang = np.linspace(0, TWO_PI, 16, endpoint=False)
    pts.append(np.stack([centre[0] + geo.lock_radius * np.cos(ang), centre[1] + geo.lock_radius * np.sin(ang)], -1))
    for p in (_back(anchor, geo.straighten), _back(f, geo.straighten)):   # room to turn onto each lead-in
        pts.append(np.stack([p[0] + 0.35 * np.cos(ang), p[1] + 0.35 * np.sin(ang)], -1))
    return np.concatenate(pts)


def choose_dock(cars: tuple[Pose, Pose], entry: Pose, objects: tuple[Point, ...], arena_half: tuple[float, float],
                tail_length: float, geo: TowGeometry, keep_off: tuple[Point, ...] = ()) -> Pose:
    """A docking spot in free space: footprint inside the fence and `dock_keep` from every object,
    as close as possible to the cars and to the sweep's entry, and with the docked pair's drive to the
    entry passing `formation_keep` clear of the objects `keep_off` (e.g. those already delivered)."""
    hx, hy = arena_half[0] - geo.wall_margin, arena_half[1] - geo.wall_margin
    obj = np.asarray(objects, float).reshape(-1, 2)
    cands: list[Pose] = []
    for x in np.arange(-hx, hx + 1e-9, 0.25):
        for y in np.arange(-hy, hy + 1e-9, 0.25):
            for th in np.arange(0.0, TWO_PI, math.pi / 6):
                a = (float(x), float(y), _wrap(float(th)))
                fp = dock_footprint(a, tail_length, geo)
                if np.any(np.abs(fp[:, 0]) > hx) or np.any(np.abs(fp[:, 1]) > hy):
                    continue
                if len(obj) and float(np.min(np.hypot(fp[:, None, 0] - obj[None, :, 0],
                                                       fp[:, None, 1] - obj[None, :, 1]))) < geo.dock_keep:
                    continue
                cands.append(a)
    if not cands:
        raise ValueError("no free space for docking (every spot is within "
                         f"{geo.dock_keep} m of an object or outside the fence)")
    # score each spot by the paths that use it: both cars' approaches (shortest Dubins words) and the
    # docked pair's formation drive to the sweep's entry; every one must stay inside the fence (the
    # formation midline by half the spacing more) and should be short
    n = len(cands)
    half = (2 * geo.lock_radius - geo.dock_side) / 2
    rho = geo.formation_radius
    q_mid = np.array([(a[0] + half * math.sin(a[2]), a[1] - half * math.cos(a[2]), a[2]) for a in cands])
    a_pre = np.array([(*_back(a, geo.straighten), a[2]) for a in cands])
    f_pre = []
    for a in cands:
        f, _ = _dock_frame(a, tail_length, geo)
        f_pre.append((*_back(f, geo.straighten), f[2]))
    lim_x, lim_y = hx + geo.wall_margin - 0.4, hy + geo.wall_margin - 0.4     # the cars' geofence, roughly

    keep = np.asarray(keep_off, float).reshape(-1, 2)

    def score(q0: np.ndarray, q1: np.ndarray, r: float, extra: float, off: float = 0.0) -> np.ndarray:
        paths = dubins.shortest(q0, q1, r)
        pts = dubins.sample_poses(paths, 48)
        out = (np.maximum(np.abs(pts[..., 0]) - (lim_x - extra), 0.0).sum(1)
               + np.maximum(np.abs(pts[..., 1]) - (lim_y - extra), 0.0).sum(1))
        near = np.zeros(len(q0))
        if off > 0.0 and len(keep):      # the docked pair's V of chain sweeps what it passes close by
            d = np.hypot(pts[..., None, 0] - keep[None, None, :, 0], pts[..., None, 1] - keep[None, None, :, 1])
            near = np.maximum(off - d, 0.0).sum((1, 2))
        return paths.length + 100.0 * out + 40.0 * near

    cost = score(q_mid, np.repeat(np.asarray(entry, float)[None], n, 0), rho, half + geo.formation_slack,
                 geo.formation_keep)
    cost += score(np.repeat(np.asarray(cars[0], float)[None], n, 0), a_pre, 0.3, 0.1)
    cost += score(np.repeat(np.asarray(cars[1], float)[None], n, 0), np.asarray(f_pre), 0.3, 0.1)
    return cands[int(np.argmin(cost))]


def _sweep_at(points: list[Point], c: Point, goal: Point, th: float, tail_length: float, object_radius: float,
              geo: TowGeometry) -> PairSweep:
    cx, cy = c
    u, n = (math.cos(th), math.sin(th)), (-math.sin(th), math.cos(th))
    s = [(p[0] - cx) * u[0] + (p[1] - cy) * u[1] for p in points]
    lat = [(p[0] - cx) * n[0] + (p[1] - cy) * n[1] for p in points]
    lc = (min(lat) + max(lat)) / 2
    # the cars pass either side of the cluster, but no wider than the joined chain allows with some sag
    half_w = min((max(lat) - min(lat)) / 2 + object_radius + geo.pass_clear, geo.max_spread * (tail_length + 0.11))
    s0 = min(s) - object_radius

    def at(along: float, side: float) -> Point:
        return (cx + along * u[0] + side * n[0], cy + along * u[1] + side * n[1])

    # after docking the follower is 2 R - dock_side to the anchor's right: centre the pair on the cluster
    a_along, a_side = s0 - geo.dock_clear, lc + (2 * geo.lock_radius - geo.dock_side) / 2
    anchor = (*at(a_along, a_side), th)
    f_start, run = _dock_frame(anchor, tail_length, geo)
    entry = (*at(s0 - geo.entry_gap, lc), th)
    spread = (at(s0 - geo.spread_before, lc + half_w), at(s0 - geo.spread_before, lc - half_w))
    depth = math.sqrt(max((tail_length + 0.11) ** 2 - geo.close_half ** 2, 0.0))
    lag = depth + 0.11 - geo.apex_pack
    past = (at(max(s) + object_radius + lag, lc + geo.close_half), at(max(s) + object_radius + lag, lc - geo.close_half))
    tg = _heading_to(((past[0][0] + past[1][0]) / 2, (past[0][1] + past[1][1]) / 2), goal)
    ug, ng = (math.cos(tg), math.sin(tg)), (-math.sin(tg), math.cos(tg))
    final = tuple((goal[0] + lag * ug[0] + sd * ng[0], goal[1] + lag * ug[1] + sd * ng[1])
                  for sd in (geo.close_half, -geo.close_half))
    return PairSweep(th, anchor, f_start, run, spread, (final[0], final[1]), past, entry, goal)


def formation(cars: tuple[Pose, Pose], target: Pose, lim: CarLimits, geo: TowGeometry,
              speed: float, clear: Clearance | None = None) -> tuple[list[S.Segment], list[S.Segment]]:
    """Both docked cars drive abreast to `target` (the pair's midpoint and heading): a Dubins path of the
    midpoint with radius `formation_radius`, each car on its offset curve (same arc centres and sweeps,
    speed scaled by its radius so both take the same time)."""
    mid = ((cars[0][0] + cars[1][0]) / 2, (cars[0][1] + cars[1][1]) / 2)
    h = math.atan2(math.sin(cars[0][2]) + math.sin(cars[1][2]), math.cos(cars[0][2]) + math.cos(cars[1][2]))
    n = (-math.sin(h), math.cos(h))
    offs = [(c[0] - mid[0]) * n[0] + (c[1] - mid[1]) * n[1] for c in cars]
    rho = geo.formation_radius
    out: tuple[list[S.Segment], list[S.Segment]] = ([], [])
    q0 = (mid[0], mid[1], h)
    if clear is not None:                      # the outer car runs half the spacing outside the midline
        clear = replace(clear, margin=clear.margin + max(abs(o) for o in offs) + geo.formation_slack)
    ps = dubins.pieces(q0, target, rho) if clear is None else clear_pieces(q0, target, rho, clear)
    for p in ps:
        ph = p.end[2]
        pn = (-math.sin(ph), math.cos(ph))
        for i, o in enumerate(offs):
            if p.kind == "LINE":
                ex, ey = p.end[0] + o * pn[0], p.end[1] + o * pn[1]
                out[i].append(S.Segment(S.LINE, speed, END_DISTANCE, _timeout(p.length, speed, lim) + 5.0, 0.0,
                                        ex, ey))
            else:
                assert p.centre is not None
                k = 1.0 if p.sweep > 0 else -1.0
                r = max(rho - k * o, 0.05)
                v = speed * r / rho
                out[i].append(S.Segment(S.ARC, v, END_DISTANCE, _timeout(abs(p.sweep) * r, v, lim) + 5.0, p.sweep,
                                        p.centre[0], p.centre[1]))
    return out


def dock_transits(anchor_car: Pose, follower_car: Pose, sweep: PairSweep, ids: tuple[int, int],
                  lim: CarLimits | None = None, geo: TowGeometry | None = None,
                  clear: Clearance | None = None) -> dict[str, Compiled]:
    """TRANSIT of both cars to their docking poses; the anchor's ends with a straight run so its tail
    lies straight behind it."""
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    a = sweep.anchor
    pre = (a[0] - geo.straighten * math.cos(a[2]), a[1] - geo.straighten * math.sin(a[2]), a[2])
    segs, poses, length = approach(anchor_car, pre, lim, clear=clear)
    segs.append(S.Segment(S.LINE, lim.speed, END_DISTANCE, _timeout(geo.straighten, lim.speed, lim), 0.0,
                          a[0], a[1]))
    poses.append(a)
    anchor_c = Compiled(S.Script(ids[0], segs), tuple(poses), length + geo.straighten,
                        ("transit",) * len(segs))
    f = sweep.follower_start
    fc = clear
    if clear is not None:      # keep off the anchor's car and tail
        vh = f[2] - math.pi                        # the (virtual) anchor heading the run is laid out for
        run_end = sweep.follower_run[0]
        tip = (run_end[0] + geo.dock_side * math.sin(vh), run_end[1] - geo.dock_side * math.cos(vh))
        tail = [(a[0] + t * (tip[0] - a[0]), a[1] + t * (tip[1] - a[1]), 0.22) for t in (0.0, 0.25, 0.5, 0.75)]
        fc = replace(clear, avoid=clear.avoid + tuple(tail))
    # a straight lead-in so the follower's own tail lies straight behind it (a curled tail drags the
    # anchor's tail along during the run and the ends never meet)
    lead = geo.straighten
    if clear is not None:      # shorten the lead-in until its start (and room to turn onto it) is inside the fence
        ring = np.linspace(0, TWO_PI, 12, endpoint=False)
        for lead in np.linspace(geo.straighten, 0.3, 10):
            b = _back(f, float(lead))
            pts = np.stack([b[0] + 0.35 * np.cos(ring), b[1] + 0.35 * np.sin(ring)], -1)
            if replace(clear, avoid=()).cost(pts) == 0.0:
                break
        lead = float(lead)
    fpre = (f[0] - lead * math.cos(f[2]), f[1] - lead * math.sin(f[2]), f[2])
    segs, poses, length = approach(follower_car, fpre, lim, clear=fc)
    segs.append(S.Segment(S.LINE, lim.speed, END_DISTANCE, _timeout(lead, lim.speed, lim), 0.0, f[0], f[1]))
    poses.append(f)
    follower_c = Compiled(S.Script(ids[1], segs), tuple(poses), length + lead, ("transit",) * len(segs))
    return {"anchor": anchor_c, "follower": follower_c}


def sample_script(start: Pose, script: S.Script, step: float = 0.02) -> np.ndarray:
    """Dense nominal (x, y, heading) samples of the LINE/ARC segments of a script (others do not move)."""
    x, y, h = start
    out = [(x, y, h)]
    for s in script.segments:
        if s.kind == S.LINE:
            d = math.hypot(s.x - x, s.y - y)
            if d < 1e-9:
                continue
            nh = math.atan2(s.y - y, s.x - x) if s.speed >= 0 else _wrap(math.atan2(s.y - y, s.x - x) + math.pi)
            for t in np.linspace(0, 1, max(2, int(d / step)))[1:]:
                out.append((x + t * (s.x - x), y + t * (s.y - y), nh))
            x, y, h = s.x, s.y, nh
        elif s.kind == S.ARC:
            r = math.hypot(x - s.x, y - s.y)
            a0 = math.atan2(y - s.y, x - s.x)
            sweep = s.arg if s.speed >= 0 else s.arg
            for t in np.linspace(0, 1, max(2, int(abs(sweep) * r / step)))[1:]:
                a = a0 + t * sweep
                out.append((s.x + r * math.cos(a), s.y + r * math.sin(a), _wrap(h + t * sweep)))
            x, y, h = out[-1]
    return np.asarray(out, float)


def predict_tail_end(path: np.ndarray, tail_length: float, rear_offset: float = 0.11) -> Point:
    """Where the tail end lies after the car drove `path` (rows x, y, heading): follow-the-leader at the
    tail's length (a dragged chain's end cuts corners like a tractrix), starting straight behind."""
    x, y, h = path[0]
    rx, ry = x - rear_offset * math.cos(h), y - rear_offset * math.sin(h)
    ex, ey = rx - tail_length * math.cos(h), ry - tail_length * math.sin(h)
    for x, y, h in path[1:]:
        rx, ry = x - rear_offset * math.cos(h), y - rear_offset * math.sin(h)
        d = math.hypot(rx - ex, ry - ey)
        if d > tail_length:
            ex, ey = rx - tail_length * (rx - ex) / d, ry - tail_length * (ry - ey) / d
    return (float(ex), float(ey))


def tail_frame(anchor: Pose, tail_end: Point, tail_length: float, rear_offset: float = 0.11) -> Pose:
    """A virtual anchor pose whose straight tail ends at `tail_end` (the follower's run is laid out
    along the anchor's actual tail, not along its heading)."""
    rx, ry = anchor[0] - rear_offset * math.cos(anchor[2]), anchor[1] - rear_offset * math.sin(anchor[2])
    w = _heading_to(tail_end, (rx, ry))
    d = tail_length + rear_offset
    return (tail_end[0] + d * math.cos(w), tail_end[1] + d * math.sin(w), w)


def with_tail(sweep: PairSweep, frame: Pose, tail_length: float, geo: TowGeometry) -> PairSweep:
    """The sweep with the follower's start and run laid out for the virtual anchor `frame`."""
    f_start, run = _dock_frame(frame, tail_length, geo)
    return replace(sweep, follower_start=f_start, follower_run=run)


def dock_run(sweep: PairSweep, ids: tuple[int, int], lim: CarLimits | None = None,
             geo: TowGeometry | None = None) -> dict[str, Compiled]:
    """DOCK: the anchor holds until docked (HOLD, END_DOCKED); the follower runs along the anchor's tail,
    half a circle at lock round its end and back until docked (LINE, ARC, LINE with END_DOCKED)."""
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    v = geo.dock_speed
    run_end, centre, back = sweep.follower_run
    f = sweep.follower_start
    l1 = math.dist(f[:2], run_end)
    segs = [S.Segment(S.LINE, v, END_DISTANCE, _timeout(l1, v, lim), 0.0, run_end[0], run_end[1]),
            S.Segment(S.ARC, v, END_DISTANCE, _timeout(math.pi * geo.lock_radius, v, lim), math.pi,
                      centre[0], centre[1]),
            S.Segment(S.LINE, v, END_DOCKED, _timeout(geo.dock_back, v, lim), 0.0, back[0], back[1])]
    th = _wrap(f[2] - math.pi)          # the (virtual) anchor heading the run is laid out for (not the sweep's)
    fposes = ((*run_end, f[2]), (*centre, th), (*back, th))
    total = sum(s.timeout for s in segs)
    a_seg = S.Segment(S.HOLD, 0.0, END_DOCKED, total + 5.0)
    return {"anchor": Compiled(S.Script(ids[0], [a_seg], role=ROLE_ANCHOR), (sweep.anchor,), 0.0, ("dock",)),
            "follower": Compiled(S.Script(ids[1], segs, role=ROLE_FOLLOWER), fposes,
                                 l1 + math.pi * geo.lock_radius + geo.dock_back, ("dock",) * 3)}


def goal_lead(sweep: PairSweep, geo: TowGeometry, clear: Clearance | None = None) -> Pose:
    """Where the loaded pair starts its straight run through the goal: the heading (and run length, at
    most `goal_run`) whose turn from just past the cluster is shortest and keeps inside the fence.

    Why: a fixed approach heading (goal to the sweep's end) often leaves too little room to turn at
    the formation radius, and the Dubins path then loops round in a full circle with the cluster.
    """
    pm = ((sweep.past[0][0] + sweep.past[1][0]) / 2, (sweep.past[0][1] + sweep.past[1][1]) / 2)
    q0 = np.array([pm[0], pm[1], sweep.heading])
    psi = np.arange(0.0, TWO_PI, math.radians(5.0))
    runs = (geo.goal_run, 0.6 * geo.goal_run, 0.35 * geo.goal_run)
    q1 = np.array([(sweep.goal[0] - r * math.cos(a), sweep.goal[1] - r * math.sin(a), a) for r in runs for a in psi])
    paths = dubins.shortest(np.repeat(q0[None], len(q1), 0), q1, geo.formation_radius)
    half = (2 * geo.lock_radius - geo.dock_side) / 2
    fence = None if clear is None else replace(clear, avoid=(), margin=clear.margin + half)   # outer car inside
    out = np.zeros(len(q1)) if fence is None else np.array([fence.cost(p) for p in dubins.sample_poses(paths, 48)])
    cost = np.asarray(paths.length, float) + 0.5 * np.repeat(geo.goal_run - np.asarray(runs), len(psi)) + out
    k = int(np.argmin(cost))
    # a turned sweep that ends with the goal (nearly) straight ahead: no turn, run on from where it ends
    to_goal = _heading_to(pm, sweep.goal)
    if (sweep.free_turn and math.dist(pm, sweep.goal) > 0.1
            and abs(_wrap(to_goal - sweep.heading)) < geo.straight_cone):
        straight = 0.0 if fence is None else fence.cost(np.linspace(pm, sweep.goal, 16))
        if straight <= float(out[k]) + 1e-9:
            return (pm[0], pm[1], to_goal)
    return (float(q1[k, 0]), float(q1[k, 1]), _wrap(float(q1[k, 2])))


def pair_transfer(cars: tuple[Pose, Pose], sweep: PairSweep, ids: tuple[int, int], lim: CarLimits | None = None,
                  geo: TowGeometry | None = None, target: int = -1,
                  clear: Clearance | None = None) -> dict[str, Compiled]:
    """Pair TRANSFER of the docked pair: each car spreads past its side of the cluster, then closes in
    near the goal (LINE, LINE at the same speed so the cars stay abreast)."""
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    v = geo.pair_speed
    out = {}
    form = formation(cars, sweep.entry, lim, geo, v, clear)
    th = sweep.heading
    qs = tuple((*q, th) for q in sweep.past)
    fmid = ((sweep.final[0][0] + sweep.final[1][0]) / 2, (sweep.final[0][1] + sweep.final[1][1]) / 2)
    lead = goal_lead(sweep, geo, clear)            # the last leg runs straight through the goal
    ug = lead[2]
    lag = math.dist(sweep.goal, fmid)
    fmid = (sweep.goal[0] + lag * math.cos(ug), sweep.goal[1] + lag * math.sin(ug))
    # loaded: turn gently; objects already at the goal end up in the V with the cluster, so only the
    # fence (not the discs round them) shapes this turn
    turn: tuple[list[S.Segment], list[S.Segment]] = ([], [])
    pm = ((qs[0][0] + qs[1][0]) / 2, (qs[0][1] + qs[1][1]) / 2)
    if math.dist(pm, lead[:2]) > 1e-6:      # else the goal lies straight ahead: no turn
        turn = formation((qs[0], qs[1]), lead, lim, geo, v, None if clear is None else replace(clear, avoid=()))
    n = (-math.sin(sweep.entry[2]), math.cos(sweep.entry[2]))
    ng = (-math.sin(ug), math.cos(ug))
    for i, (role, rl) in enumerate((("anchor", ROLE_LEADER), ("follower", ROLE_FOLLOWER))):
        off = (cars[i][0] - cars[1 - i][0]) * n[0] + (cars[i][1] - cars[1 - i][1]) * n[1]
        side = 0.5 * abs(off) if i == 0 else -0.5 * abs(off)
        p0 = (sweep.entry[0] + side * n[0], sweep.entry[1] + side * n[1])
        w, q = sweep.spread[i], sweep.past[i]
        sd = geo.close_half if i == 0 else -geo.close_half
        e = (fmid[0] + sd * ng[0], fmid[1] + sd * ng[1])
        legs = [(p0, w), (w, q)]
        segs = list(form[i]) + [S.Segment(S.LINE, v, END_DISTANCE, _timeout(math.dist(a, b), v, lim) + 5.0, 0.0,
                                          b[0], b[1]) for a, b in legs] + list(turn[i])
        run = max(geo.goal_run, math.dist(lead[:2], e))
        segs.append(S.Segment(S.LINE, v, END_DISTANCE, _timeout(run + 1.0, v, lim) + 5.0, 0.0, e[0], e[1]))
        poses = tuple([(*p0, sweep.entry[2])] * len(form[i]) + [(*b, _heading_to(a, b)) for a, b in legs]
                      + [(*lead[:2], ug)] * len(turn[i]) + [(*e, ug)])
        out[role] = Compiled(S.Script(ids[i], segs, target=target, role=rl), poses,
                             sum(math.dist(a, b) for a, b in legs), ("pair",) * len(segs))
    return out


def split_run(hold: Pose, drive: Pose, ids: tuple[int, int], lim: CarLimits | None = None,
              geo: TowGeometry | None = None) -> dict[str, Compiled]:
    """SPLIT (§3.5: one robot stops while the other moves until the tails' length is exceeded).

    The hold car waits (SPLIT role 0, END_UNDOCKED); the drive car reverses straight back (SPLIT role 1 at
    -`split_speed`, END_UNDOCKED, at most `split_reach`), then `split_after` further so the ends
    separate past the magnets' re-arm distance. Why reverse: after a pair transfer the cluster lies
    in the V of chain just ahead of the joined ends; driving on (or turning outwards) pulls the chain
    taut across the cluster and drags it out of the goal (measured in the HIL world: 0.3-1.0 m),
    while reversing pulls the joined ends back along the hold car's tail, away from the cluster
    (0.1 m). SPLIT segments run relative to where the car is when they start, so the second one
    measures its distance from wherever the magnets actually parted.
    """
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    v = -abs(geo.split_speed)
    d_segs = [S.Segment(S.SPLIT, v, END_UNDOCKED, _timeout(geo.split_reach, v, lim), 1.0, z=geo.split_reach),
              S.Segment(S.SPLIT, v, END_DISTANCE, _timeout(geo.split_after, v, lim), 1.0, z=geo.split_after)]
    h = S.Segment(S.SPLIT, 0.0, END_UNDOCKED, d_segs[0].timeout + 2.0, 0.0)     # role 0: hold
    back = split_reach_end(drive, geo)
    return {"hold": Compiled(S.Script(ids[0], [h], role=ROLE_ANCHOR), (hold,), 0.0, ("split",)),
            "drive": Compiled(S.Script(ids[1], d_segs, role=ROLE_FOLLOWER), (back, back),
                              geo.split_reach + geo.split_after, ("split",) * 2)}


def split_reach_end(drive: Pose, geo: TowGeometry) -> Pose:
    """Farthest the reversing car can get (undocking at the very end of `split_reach`)."""
    d = geo.split_reach + geo.split_after
    return (drive[0] - d * math.cos(drive[2]), drive[1] - d * math.sin(drive[2]), drive[2])


def split_pick(cars: tuple[Pose, Pose], objects: tuple[Point, ...] = (), clear: Clearance | None = None,
               geo: TowGeometry | None = None, object_radius: float = 0.075) -> int:
    """Which car of a docked pair reverses in a SPLIT (index 0 or 1): the one whose reverse line keeps
    inside the fence and farthest off the objects (object radius + 0.12 m: half a car and slack), ties
    going to car 1.

    Why: the reversing car passes the delivered cluster; a car body that hits an object shoves it out of
    the goal (cars collide with objects, not with tails)."""
    geo = geo or TowGeometry()
    fence = replace(clear, avoid=()) if clear is not None else None
    obj = np.asarray(objects, float).reshape(-1, 2)
    keep = object_radius + 0.12
    cost = []
    for car in cars:
        end = split_reach_end(car, geo)
        pts = np.linspace(car[:2], end[:2], 24)
        bad = 0.0 if fence is None else fence.cost(pts)
        if len(obj):
            d = np.hypot(pts[:, None, 0] - obj[None, :, 0], pts[:, None, 1] - obj[None, :, 1])
            bad += float(np.maximum(keep - d, 0.0).sum())
        cost.append(bad)
    return 0 if cost[0] < cost[1] - 1e-9 else 1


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
                         target: int = -1, clear: Clearance | None = None) -> Compiled:
    """A planner `RobotMotion` (approach_pose + arena-frame segments): Dubins u- to the approach pose
    (keeping `clear` when given), then its segments as they are."""
    lim = lim or CarLimits()
    appr = tuple(float(v) for v in rm.approach_pose)
    pre, robot = _back_off(robot, clear, lim)
    if not pre and clear is not None:
        pre, robot = _make_room(robot, (appr[0], appr[1], appr[2]), clear, lim)
    segs, poses, length = approach(robot, (appr[0], appr[1], appr[2]), lim, clear=clear)
    segs, poses = pre + segs, [robot] * len(pre) + poses
    phases = ["u-"] * len(segs)
    end = tuple(float(v) for v in rm.end_pose)
    for ms in rm.segments:
        segs.append(segment_from_motion(ms))
        poses.append((end[0], end[1], end[2]))     # the planner predicts only the rest pose
        phases.append(str(getattr(ms, "phase", "u")))
    return Compiled(S.Script(script_id, segs, target=target), tuple(poses), length, tuple(phases))


ROOM_MOVES = (-0.35, 0.35, -0.6, 0.6)      # m: straight moves tried before a u- that cannot keep clear


def _make_room(robot: Pose, start: Pose, clear: Clearance, lim: CarLimits) -> tuple[list[S.Segment], Pose]:
    """A short straight move (reverse or forward) first, when every Dubins word from here intrudes.

    Why: a car that stopped 0.4 m from the object facing it, with a block or wall beside it, has no
    word that keeps clear; the least-bad one can run straight through the object and push it metres
    (paper_obstacle with a non-uniform floor). Backing away first usually leaves room to turn. The move
    is taken only when it lowers the intrusion (the move's own points included)."""
    rho = lim.turning_radius
    base = _choose_word(robot, start, rho, clear)[1]
    if base == 0.0:
        return [], robot
    x, y, h = robot
    best: tuple[float, float, float] | None = None         # (intrusion, |move|, move)
    def nearest(px: float, py: float) -> float:
        return min((math.hypot(px - a[0], py - a[1]) for a in clear.avoid), default=math.inf)

    for d in ROOM_MOVES:
        nx, ny = x + d * math.cos(h), y + d * math.sin(h)
        if nearest(nx, ny) < nearest(x, y):
            continue                                        # making room means moving away from them
        line = np.column_stack([np.linspace(x, nx, 16), np.linspace(y, ny, 16)])
        bad = clear.cost(line[1:]) + _choose_word((nx, ny, h), start, rho, clear, exempt_own=False)[1]
        if bad < base - 1e-6 and (best is None or (bad, abs(d)) < best[:2]):
            best = (bad, abs(d), d)
    if best is None:
        return [], robot
    d = best[2]
    nx, ny = x + d * math.cos(h), y + d * math.sin(h)
    v = math.copysign(min(lim.speed, 0.3), d)
    return [S.Segment(S.LINE, v, END_DISTANCE, _timeout(abs(d), v, lim), 0.0, nx, ny)], (nx, ny, h)


def _back_off(robot: Pose, clear: Clearance | None, lim: CarLimits, dist: float = 0.35,
              cone: float = math.radians(70)) -> tuple[list[S.Segment], Pose]:
    """A straight move away from an avoid disc the car starts inside of (in front: reverse; behind: forward).

    Why: after a strike the car can stop with the object just ahead of its bumper; every Dubins word
    then starts by pushing the object with the car body.
    """
    if clear is None:
        return [], robot
    x, y, h = robot
    for ax, ay, r in clear.avoid:
        d = math.hypot(ax - x, ay - y)
        if d >= r + 0.1:
            continue
        bearing = abs(_wrap(math.atan2(ay - y, ax - x) - h))
        if bearing < cone or bearing > math.pi - cone:
            sgn = -1.0 if bearing < cone else 1.0
            nx, ny = x + sgn * dist * math.cos(h), y + sgn * dist * math.sin(h)
            v = sgn * min(lim.speed, 0.3)
            return [S.Segment(S.LINE, v, END_DISTANCE, _timeout(dist, v, lim), 0.0, nx, ny)], (nx, ny, h)
    return [], robot


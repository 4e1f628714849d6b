"""MOCCT recipes of a docked pair (chapter 4; hil/README "Dock", "Pair tow"): where the pair docks,
how it sweeps a cluster to a goal, and the scripts of both cars (docking run, formation drives, pair
transfer, pair tow), all as LINE/ARC/HOLD segments the car runs (it refuses DOCK/PAIR).

Why here: these are MOCCT's two-robot actions carried out with chain tails; groundstation/fleet
encodes and sends the scripts, groundstation/planning/validity.py says where a car may drive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from groundstation.fleet.scripts import (
    END_DISTANCE,
    END_DOCKED,
    END_TIME,
    ROLE_ANCHOR,
    ROLE_FOLLOWER,
    ROLE_LEADER,
    CarLimits,
    Compiled,
    approach,
    line_to,
    segment_timeout,
)
from groundstation.geometry import TWO_PI, Point, Pose, wrap
from groundstation.mocct.recipes import TowGeometry, heading_to
from groundstation.planning import dubins
from groundstation.planning.validity import Clearance, clear_pieces
from protocol import script as S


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
               free_dock: bool = False, keep_off: tuple[Point, ...] = (),
               dock_half: tuple[float, float] | None = None) -> PairSweep:
    """The dock + sweep geometry for a cluster of objects at `points` to `goal`.

    The sweep heads for the goal when the V of chain behind the pair fits inside the arena that way;
    otherwise the heading is turned (up to 120 degrees either way) until it fits, and the cars turn for
    the goal once they are past the cluster. With `cars` the docking spot is searched in free space
    (clear of `points` and `others`) near the cars when `free_dock`, and the docked pair drives to the
    sweep's entry in formation; otherwise the pair docks just upstream of the cluster. `dock_half`
    (default `arena_half`) bounds the free docking spot alone: a dock is a slow, tight manoeuvre the cars
    drive on their own estimate, so it may keep a wider fence margin than the sweep, whose heading search
    needs the room near a wall (paper_f2's cluster at the top wall).
    """
    geo = geo or TowGeometry()
    ranked = sweep_candidates(points, goal, tail_length, object_radius, geo, arena_half, free_dock)
    sw = ranked[0][1]
    if free_dock and cars is not None and arena_half is not None:
        anchor = choose_dock(cars, sw.entry, tuple(points) + tuple(others), dock_half or arena_half, tail_length, geo,
                             tuple(keep_off))
        f_start, run = dock_frame(anchor, tail_length, geo)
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
    th0 = heading_to((cx, cy), goal) if math.dist((cx, cy), goal) > 1e-6 else 0.0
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
        apex = back_point(e, tail_length + 0.11 + 0.2)
        pmid = ((sw.past[0][0] + sw.past[1][0]) / 2, (sw.past[0][1] + sw.past[1][1]) / 2)
        ahead = geo.formation_radius + geo.close_half + geo.formation_slack
        turn_room = (pmid[0] + ahead * math.cos(sw.heading), pmid[1] + ahead * math.sin(sw.heading))
        base = [e[:2], *sw.spread, *sw.past]
        if not free_dock:
            base += [sw.anchor[:2], back_point(sw.anchor, geo.straighten), sw.follower_start[:2], *sw.follower_run]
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


def back_point(p: Pose, d: float) -> Point:
    """The point `d` m behind pose p."""
    return (p[0] - d * math.cos(p[2]), p[1] - d * math.sin(p[2]))


def dock_frame(anchor: Pose, tail_length: float, geo: TowGeometry) -> tuple[Pose, tuple[Point, Point, Point]]:
    """Follower start and run (run end, turn centre, end of the return leg) for an anchor pose."""
    th = anchor[2]
    u, n = (math.cos(th), math.sin(th)), (-math.sin(th), math.cos(th))

    def at(along: float, side: float) -> Point:
        return (anchor[0] + along * u[0] + side * n[0], anchor[1] + along * u[1] + side * n[1])

    f_start = (*at(geo.dock_ahead, geo.dock_side_start), wrap(th + math.pi))
    run = -(tail_length + 0.11 + geo.dock_past)
    return f_start, (at(run, geo.dock_side), at(run, geo.dock_side - geo.lock_radius),
                     at(run + geo.dock_back, geo.dock_side - 2 * geo.lock_radius))


def dock_footprint(anchor: Pose, tail_length: float, geo: TowGeometry) -> np.ndarray:
    """Points the docking manoeuvre sweeps (both cars' lead-ins, the anchor's tail, the run and turn)."""
    f, (run_end, centre, back) = dock_frame(anchor, tail_length, geo)
    segs = [(back_point(anchor, geo.straighten), anchor[:2]), (back_point(f, geo.straighten), f[:2]), (f[:2], run_end),
            (anchor[:2], back_point(anchor, tail_length + 0.11)), (centre, back)]
    pts = [np.linspace(a, b, 12) for a, b in segs]
    ang = np.linspace(0, TWO_PI, 16, endpoint=False)
    pts.append(np.stack([centre[0] + geo.lock_radius * np.cos(ang), centre[1] + geo.lock_radius * np.sin(ang)], -1))
    for p in (back_point(anchor, geo.straighten), back_point(f, geo.straighten)):   # room to turn onto each lead-in
        pts.append(np.stack([p[0] + 0.35 * np.cos(ang), p[1] + 0.35 * np.sin(ang)], -1))
    return np.concatenate(pts)


def choose_dock(cars: tuple[Pose, Pose], entry: Pose, objects: tuple[Point, ...], arena_half: tuple[float, float],
                tail_length: float, geo: TowGeometry, keep_off: tuple[Point, ...] = ()) -> Pose:
    """A docking spot in free space: footprint inside the fence and `dock_keep` from every object,
    as close as possible to the cars and to the sweep's entry, and with the docked pair's drive to the
    entry passing `formation_keep` clear of the objects `keep_off` (e.g. those already delivered)."""
    hx, hy = arena_half[0] - geo.wall_margin, arena_half[1] - geo.wall_margin
    obj = np.asarray(objects, float).reshape(-1, 2)
    inside: list[tuple[Pose, float]] = []          # spots inside the fence, with their clearance from objects
    for x in np.arange(-hx, hx + 1e-9, 0.25):
        for y in np.arange(-hy, hy + 1e-9, 0.25):
            for th in np.arange(0.0, TWO_PI, math.pi / 6):
                a = (float(x), float(y), wrap(float(th)))
                fp = dock_footprint(a, tail_length, geo)
                if np.any(np.abs(fp[:, 0]) > hx) or np.any(np.abs(fp[:, 1]) > hy):
                    continue
                gap = float(np.min(np.hypot(fp[:, None, 0] - obj[None, :, 0], fp[:, None, 1] - obj[None, :, 1]))
                            ) if len(obj) else math.inf
                inside.append((a, gap))
    if not inside:
        raise ValueError("no free space for docking (no docking footprint fits inside the fence)")
    cands = [a for a, gap in inside if gap >= geo.dock_keep]
    if not cands:
        # a crowded floor (§4.5.1's random instances with 1 m tails): no spot keeps dock_keep from every
        # object; dock where the footprint keeps the most room (within 5 cm of the best), never fail the step
        best = max(gap for _, gap in inside)
        cands = [a for a, gap in inside if gap >= best - 0.05]
    # score each spot by the paths that use it: both cars' approaches (shortest Dubins words) and the
    # docked pair's formation drive to the sweep's entry; every one must stay inside the fence (the
    # formation midline by half the spacing more) and should be short
    n = len(cands)
    half = (2 * geo.lock_radius - geo.dock_side) / 2
    rho = geo.formation_radius
    q_mid = np.array([(a[0] + half * math.sin(a[2]), a[1] - half * math.cos(a[2]), a[2]) for a in cands])
    a_pre = np.array([(*back_point(a, geo.straighten), a[2]) for a in cands])
    f_pre = []
    for a in cands:
        f, _ = dock_frame(a, tail_length, geo)
        f_pre.append((*back_point(f, geo.straighten), f[2]))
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
    f_start, run = dock_frame(anchor, tail_length, geo)
    entry = (*at(s0 - geo.entry_gap, lc), th)
    spread = (at(s0 - geo.spread_before, lc + half_w), at(s0 - geo.spread_before, lc - half_w))
    depth = math.sqrt(max((tail_length + 0.11) ** 2 - geo.close_half ** 2, 0.0))
    lag = depth + 0.11 - geo.apex_pack
    past = (at(max(s) + object_radius + lag, lc + geo.close_half), at(max(s) + object_radius + lag, lc - geo.close_half))
    tg = heading_to(((past[0][0] + past[1][0]) / 2, (past[0][1] + past[1][1]) / 2), goal)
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
                out[i].append(S.Segment(S.LINE, speed, END_DISTANCE, segment_timeout(p.length, speed, lim) + 5.0, 0.0,
                                        ex, ey))
            else:
                assert p.centre is not None
                k = 1.0 if p.sweep > 0 else -1.0
                r = max(rho - k * o, 0.05)
                v = speed * r / rho
                out[i].append(S.Segment(S.ARC, v, END_DISTANCE, segment_timeout(abs(p.sweep) * r, v, lim) + 5.0, p.sweep,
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
    segs.append(S.Segment(S.LINE, lim.speed, END_DISTANCE, segment_timeout(geo.straighten, lim.speed, lim), 0.0,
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
            b = back_point(f, float(lead))
            pts = np.stack([b[0] + 0.35 * np.cos(ring), b[1] + 0.35 * np.sin(ring)], -1)
            if replace(clear, avoid=()).cost(pts) == 0.0:
                break
        lead = float(lead)
    fpre = (f[0] - lead * math.cos(f[2]), f[1] - lead * math.sin(f[2]), f[2])
    segs, poses, length = approach(follower_car, fpre, lim, clear=fc)
    segs.append(S.Segment(S.LINE, lim.speed, END_DISTANCE, segment_timeout(lead, lim.speed, lim), 0.0, f[0], f[1]))
    poses.append(f)
    follower_c = Compiled(S.Script(ids[1], segs), tuple(poses), length + lead, ("transit",) * len(segs))
    return {"anchor": anchor_c, "follower": follower_c}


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
    w = heading_to(tail_end, (rx, ry))
    d = tail_length + rear_offset
    return (tail_end[0] + d * math.cos(w), tail_end[1] + d * math.sin(w), w)


def with_tail(sweep: PairSweep, frame: Pose, tail_length: float, geo: TowGeometry) -> PairSweep:
    """The sweep with the follower's start and run laid out for the virtual anchor `frame`."""
    f_start, run = dock_frame(frame, tail_length, geo)
    return replace(sweep, follower_start=f_start, follower_run=run)


def dock_run(sweep: PairSweep, ids: tuple[int, int], lim: CarLimits | None = None,
             geo: TowGeometry | None = None) -> dict[str, Compiled]:
    """DOCK: the anchor holds until docked (HOLD, END_DOCKED); the follower runs along the anchor's tail,
    half a circle at lock round its end and back until docked (LINE, ARC, LINE with END_DOCKED)."""
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    segs, fposes, length = _run_segments(sweep.follower_start, sweep.follower_run, lim, geo)
    total = sum(s.timeout for s in segs)
    a_seg = S.Segment(S.HOLD, 0.0, END_DOCKED, total + 5.0)
    return {"anchor": Compiled(S.Script(ids[0], [a_seg], role=ROLE_ANCHOR), (sweep.anchor,), 0.0, ("dock",)),
            "follower": Compiled(S.Script(ids[1], segs, role=ROLE_FOLLOWER), fposes, length, ("dock",) * 3)}


def _run_segments(f: Pose, follower_run: tuple[Point, Point, Point], lim: CarLimits,
                  geo: TowGeometry) -> tuple[list[S.Segment], tuple[Pose, Pose, Pose], float]:
    """The follower's docking run from `f`: LINE along the anchor's tail, ARC at lock round its end, LINE
    back until the magnets join (END_DOCKED); with the poses after each and the nominal length."""
    v = geo.dock_speed
    run_end, centre, back = follower_run
    l1 = math.dist(f[:2], run_end)
    segs = [line_to(run_end[0], run_end[1], v, l1, lim),
            S.Segment(S.ARC, v, END_DISTANCE, segment_timeout(math.pi * geo.lock_radius, v, lim), math.pi,
                      centre[0], centre[1]),
            line_to(back[0], back[1], v, geo.dock_back, lim, end=END_DOCKED)]
    th = wrap(f[2] - math.pi)          # the (virtual) anchor heading the run is laid out for (not the sweep's)
    return segs, ((*run_end, f[2]), (*centre, th), (*back, th)), l1 + math.pi * geo.lock_radius + geo.dock_back


def dock(anchor: Pose, follower: Pose, ids: tuple[int, int], lim: CarLimits | None = None,
         geo: TowGeometry | None = None, clear: Clearance | None = None) -> dict[str, Compiled]:
    """DOCK where the anchor stands (no cluster to sweep next): the anchor holds until docked (HOLD,
    END_DOCKED); the follower drives (Dubins, then a straight lead-in so its tail lies straight) to the
    start of its run beside the anchor's tail, then the LINE, ARC, LINE docking run of `dock_run`.

    Why: the car runs no DOCK segment; this is the docked-pair path's approach, laid out for a tail
    lying straight behind the anchor."""
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    f_start, run = dock_frame(anchor, geo.tail_length, geo)
    pre = (*back_point(f_start, geo.straighten), f_start[2])
    segs, poses, length = approach(follower, pre, lim, clear=clear)
    segs.append(line_to(f_start[0], f_start[1], lim.speed, geo.straighten, lim))
    poses.append(f_start)
    run_segs, run_poses, _ = _run_segments(f_start, run, lim, geo)
    phases = ("u-",) * len(segs) + ("dock",) * len(run_segs)
    segs += run_segs
    hold = S.Segment(S.HOLD, 0.0, END_DOCKED, sum(s.timeout for s in segs) + 5.0)
    return {"anchor": Compiled(S.Script(ids[0], [hold], role=ROLE_ANCHOR), (anchor,), 0.0, ("dock",)),
            "follower": Compiled(S.Script(ids[1], segs, role=ROLE_FOLLOWER), tuple(poses) + run_poses,
                                 length + geo.straighten, phases)}


def pair_tow(cars: tuple[Pose, Pose], goal: Point, ids: tuple[int, int], lim: CarLimits | None = None,
             geo: TowGeometry | None = None, clear: Clearance | None = None) -> dict[str, Compiled]:
    """Pair towing of a docked pair (leader, follower) to `goal`: both cars drive abreast in formation
    (LINE/ARC on offset curves of the pair's midline, `formation`), arriving headed from the pair's
    midpoint to the goal.

    Why: the car runs no PAIR segment; the docked pair's formation drive is what the pair transfer
    already uses."""
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    mid = ((cars[0][0] + cars[1][0]) / 2, (cars[0][1] + cars[1][1]) / 2)
    th = heading_to(mid, goal) if math.dist(mid, goal) > 1e-6 else cars[0][2]
    form = formation(cars, (goal[0], goal[1], th), lim, geo, geo.pair_speed, clear)
    h = math.atan2(math.sin(cars[0][2]) + math.sin(cars[1][2]), math.cos(cars[0][2]) + math.cos(cars[1][2]))
    n, ng = (-math.sin(h), math.cos(h)), (-math.sin(th), math.cos(th))
    out = {}
    for i, (role, rl) in enumerate((("leader", ROLE_LEADER), ("follower", ROLE_FOLLOWER))):
        off = (cars[i][0] - mid[0]) * n[0] + (cars[i][1] - mid[1]) * n[1]
        end = (goal[0] + off * ng[0], goal[1] + off * ng[1], th)
        segs = form[i] or [S.Segment(S.HOLD, 0.0, END_TIME, 0.1)]
        out[role] = Compiled(S.Script(ids[i], segs, role=rl), (end,) * len(segs), math.dist(mid, goal),
                             ("pair",) * len(segs))
    return out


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
    to_goal = heading_to(pm, sweep.goal)
    if (sweep.free_turn and math.dist(pm, sweep.goal) > 0.1
            and abs(wrap(to_goal - sweep.heading)) < geo.straight_cone):
        straight = 0.0 if fence is None else fence.cost(np.linspace(pm, sweep.goal, 16))
        if straight <= float(out[k]) + 1e-9:
            return (pm[0], pm[1], to_goal)
    return (float(q1[k, 0]), float(q1[k, 1]), wrap(float(q1[k, 2])))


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
        segs = list(form[i]) + [S.Segment(S.LINE, v, END_DISTANCE, segment_timeout(math.dist(a, b), v, lim) + 5.0, 0.0,
                                          b[0], b[1]) for a, b in legs] + list(turn[i])
        run = max(geo.goal_run, math.dist(lead[:2], e))
        segs.append(S.Segment(S.LINE, v, END_DISTANCE, segment_timeout(run + 1.0, v, lim) + 5.0, 0.0, e[0], e[1]))
        poses = tuple([(*p0, sweep.entry[2])] * len(form[i]) + [(*b, heading_to(a, b)) for a, b in legs]
                      + [(*lead[:2], ug)] * len(turn[i]) + [(*e, ug)])
        out[role] = Compiled(S.Script(ids[i], segs, target=target, role=rl), poses,
                             sum(math.dist(a, b) for a, b in legs), ("pair",) * len(segs))
    return out

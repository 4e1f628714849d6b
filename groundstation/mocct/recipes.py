"""MOCCT recipes for one car (chapter 4): TRANSIT, TRANSFER (hook, tow, unhook) and SPLIT, as motion
scripts in arena frame; the docked pair's recipes (docking, pair sweep, pair tow) are in docking.py.

Why here: a recipe is how MOCCT's actions are carried out with a chain tail (hil/README "Hook",
"Split"); the fleet layer only encodes the scripts (groundstation/fleet/scripts.py) and sends them,
and where a car may drive is the validity checker's (groundstation/planning/validity.py).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from groundstation.fleet.scripts import (
    END_DISTANCE,
    END_HOOKED,
    END_TIME,
    END_UNDOCKED,
    ROLE_ANCHOR,
    ROLE_FOLLOWER,
    CarLimits,
    Compiled,
    Move,
    approach,
    propagate,
    segment_timeout,
)
from groundstation.geometry import TWO_PI, Point, Pose, wrap
from groundstation.planning.validity import Clearance, clear_path
from protocol import script as S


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


# Tail a car's hook spends before the loop round the object starts (eq 4.14's d_r), measured in the HIL
# world winding at steering lock (calibration/README.md "Tow per tail length"): the car's body keeps its
# tail pin >= 0.18 m off the object's surface, so the end only reaches its own tail (the buckle) when
# L >= perimeter + this. A 7.5 cm cylinder (0.47 m): 0.58 m never buckles, 0.60 m does.
HOOK_REACH = 0.13


def hook_min_tail(perimeter: float) -> float:
    """Shortest tail (m) whose single-car hook buckles round a load of this wrapped perimeter (m)."""
    return perimeter + HOOK_REACH


def shape_perimeter(shape: str, size: float) -> float:
    """Wrapped (convex-hull) perimeter of a scenario object: size = radius, or circumradius of a polygon."""
    n = {"square": 4, "triangle": 3, "star": 5}.get(shape)      # a star's hull is its outer pentagon
    return 2 * math.pi * size if n is None else 2 * n * size * math.sin(math.pi / n)


@dataclass(frozen=True)
class DeliverySlot:
    """Where and how a single-car tow leaves its bundle in a goal (`delivery_slot`)."""

    point: Point              # the bundle is left here (inside the goal)
    heading: float            # the tow's heading through `point` (the car ends `lag` beyond it)
    via: tuple[Point, ...] = ()  # the car turns at these points, the last onto `heading` (none: one straight tow)
    gap: float = math.inf     # nearest delivered object to the car's way in and out (m)

    @property
    def clear(self) -> bool:
        return self.gap >= DELIVERY_CLEAR - 1e-9


# A car's way into and out of a goal keeps its centre this far from every object already delivered there:
# half a car width (0.065 m) plus an object radius (0.075 m) plus 6 cm of tracking (the straight tow
# holds its line within ~2 cm, the chain's swing behind it takes the rest).
DELIVERY_CLEAR = 0.2
# Where a tow leaves its bundle: within LAND_ALONG of its slot along the tow line (calibration/README.md "Tow
# per tail length": error up to 0.083 m with the ideal floor; paper_f2 under the `lab` profile, its first
# delivery aimed radially at the far rim 0.225 m out, landed 0.32 m out: 0.095 m long) and LAND_ACROSS across
# it; both inside the goal.
LAND_ALONG = 0.10
LAND_ACROSS = 0.05


def tow_lag(geo: TowGeometry) -> float:
    """How far the hooked bundle trails behind the towing car (m) for `geo.tail_length`."""
    return max(0.1, geo.tow_lag + geo.tow_lag_per_m * (geo.tail_length - 0.70))


def turn_run(turn: float, lag: float, tolerance: float) -> float:
    """How far the car must drive straight after turning by `turn` (rad) while towing at `lag` before the
    bundle trails within `tolerance` (m) of its new line: the bundle follows a tractrix, whose angle off
    the car's line decays as tan(a / 2) = tan(turn / 2) exp(-s / lag) (the chain straightens the way
    validity.Clearance.wrong_turn describes); its offset is lag sin(a)."""
    a_tol = math.asin(min(1.0, tolerance / lag))
    t0 = math.tan(min(abs(turn), math.pi - 1e-3) / 2)
    t1 = math.tan(a_tol / 2)
    return 0.0 if t0 <= t1 else lag * math.log(t0 / t1)


def delivery_slot(bundle: Point, goal: Point, delivered: tuple[Point, ...], lag: float,
                  goal_radius: float = 0.30, object_radius: float = 0.075, clear: float = DELIVERY_CLEAR,
                  fence: Clearance | None = None, geo: TowGeometry | None = None,
                  max_turn: float = 2 * math.pi / 3) -> DeliverySlot:
    """Where to leave a bundle in a goal that already holds `delivered` objects, and the way in: a slot
    inside the goal (its centre at most goal_radius - object_radius from the goal's, so the bundle lies
    wholly inside and lands within an object radius of it) whose tow keeps the car `clear` of every
    delivered object on its way in (the bundle's line and the car `lag` beyond the slot) and out (the
    unhook: reverse, half a circle at lock, drive off), inside `fence` and off the discs it avoids (cars).

    Why: the tow drives the car straight through its delivery point and `lag` (0.55 m with a 1 m tail)
    beyond it, so any straight tow from the bundle crosses the goal on one line; once a goal holds two or
    three objects no line from the next bundle keeps clear of them and each further delivery shoved the
    earlier ones out (issue 33's random family: 38 of 62 exits of delivered objects happened during a
    tow, the towing car within 0.2 m). A tow may therefore turn, at `via` outside the goal, onto a free
    lane (once; twice when the bundle lies near the goal and its free lanes point back at it); the straight
    run after the last turn is long enough (`turn_run`) for the bundle to trail on the lane within an
    object radius before it reaches the slot, and every leg before it is longer than the lag.

    Preference among clear ways: one straight tow, then the slot farthest out (the goal fills from its rim
    inwards), then the smallest turn. Why the rim first: a lane
    tangent to the ring of slots keeps every object already on the ring on its inner side, ρ(1 - cos δ)
    off it for a neighbour δ round the ring (>= 0.2 m from δ = 85°), so four deliveries find clear lanes;
    filled from the centre, the centre object bars every lane within 0.2 m of it and the ring lanes cross
    each other (measured on 12 random goals and 6 bundles each: 3.0 clear deliveries per goal from the
    centre out, 3.5 from the rim in). When no way is clear, the one with the largest gap (a glancing car
    nudges an object; one driven through it shoves it out).
    """
    geo = geo or TowGeometry()
    if not delivered:               # an empty goal: its centre, one straight tow (what the shipped scenarios run)
        w = wind_end(bundle, heading_to(bundle, goal), geo.wind_radius)
        return DeliverySlot(goal, heading_to(w, goal) if math.dist(w, goal) > 1e-6 else 0.0)
    rho_max = max(0.0, goal_radius - object_radius)
    slots: list[Point] = [goal]
    for rho in (0.5 * rho_max, rho_max):
        n = 8 if rho < rho_max else 16
        slots += [(goal[0] + rho * math.cos(2 * math.pi * k / n), goal[1] + rho * math.sin(2 * math.pi * k / n))
                  for k in range(n)]
    best: tuple[tuple, DeliverySlot] | None = None
    walls = replace(fence, avoid=()) if fence is not None else None

    def consider(p: Point, psi: float, vias: tuple[Point, ...], w: Point) -> bool:
        nonlocal best
        way = [w, *vias, (p[0] + lag * math.cos(psi), p[1] + lag * math.sin(psi))]
        out = _unhook_way(way[-1], psi, geo)
        gap = min((min(_poly_gap(q, way), _poly_gap(q, out)) for q in delivered), default=math.inf)
        gap = min(gap, _poly_gap(p, out))                   # the car leaves its own delivery alone too
        pts = np.vstack([_sample(way), _sample(out)])
        wall_bad = 0.0 if fence is None else walls.cost(pts)
        disc_bad = 0.0 if fence is None else fence.cost(pts) - wall_bad      # the discs `fence` avoids (cars)
        ok = gap >= clear - 1e-9 and wall_bad == 0.0 and disc_bad <= 1e-9
        rho = math.dist(p, goal)
        spread = min((math.dist(p, q) for q in delivered), default=1.0)
        # the fence first (leaving it stops the car), then the delivered objects, then the cars' discs
        key = ((0, len(vias), -round(rho, 3), -round(min(spread, 1.0), 2), _turns(way, psi)) if ok
               else (1, wall_bad > 0.0, -round(min(gap, clear), 3), round(disc_bad, 2), len(vias), round(rho, 3)))
        if best is None or key < best[0]:
            best = (key, DeliverySlot(p, psi, vias, gap))
        return ok

    lanes: list[tuple[Point, float]] = []
    for p in slots:
        if math.dist(bundle, p) > geo.wind_radius + 1e-6:
            w = wind_end(bundle, heading_to(bundle, p), geo.wind_radius)
            psi = heading_to(w, p)
            if _lands(p, psi, goal, goal_radius):
                consider(p, psi, (), w)
        for k in range(24):
            psi = 2 * math.pi * k / 24
            if not _lands(p, psi, goal, goal_radius):
                continue
            lanes.append((p, psi))
            for s in STAGE_RUNS:                            # one turn, at v, onto the lane
                v = (p[0] - s * math.cos(psi), p[1] - s * math.sin(psi))
                if math.dist(bundle, v) < lag + 0.1:          # the bundle trails straight before the turn
                    continue
                w = wind_end(bundle, heading_to(bundle, v), geo.wind_radius)
                turn = abs(wrap(psi - heading_to(w, v)))
                if turn > max_turn or s < turn_run(turn, lag, object_radius) or s < goal_radius + clear:
                    continue
                consider(p, psi, (v,), w)
                break
    if best is not None and best[0][0] == 0:
        return best[1]
    # no clear way with one turn (a bundle near the goal whose free lanes point back at it): two turns,
    # the first leg away and round, each leg long enough for the bundle to trail behind the car
    for p, psi in lanes:
        ux, uy = math.cos(psi), math.sin(psi)
        found = False
        for s in STAGE_RUNS:
            v2 = (p[0] - s * ux, p[1] - s * uy)
            for beta in (math.pi / 3, -math.pi / 3, math.pi / 2, -math.pi / 2, 2 * math.pi / 3, -2 * math.pi / 3):
                if abs(beta) > max_turn + 1e-9 or s < turn_run(beta, lag, object_radius) or s < goal_radius + clear:
                    continue
                for leg in (lag + 0.1, 0.9, 1.2):
                    h1 = psi - beta
                    v1 = (v2[0] - leg * math.cos(h1), v2[1] - leg * math.sin(h1))
                    if math.dist(bundle, v1) < lag + 0.1:
                        continue
                    w = wind_end(bundle, heading_to(bundle, v1), geo.wind_radius)
                    if abs(wrap(h1 - heading_to(w, v1))) > max_turn:
                        continue
                    if consider(p, psi, (v1, v2), w):
                        found = True
                        break
                if found:
                    break
            if found:
                break
    assert best is not None
    return best[1]


# Straight runs (m) onto a delivery lane that a turning tow tries, shortest first.
STAGE_RUNS = (0.5, 0.8, 1.1, 1.4, 1.7)


def _lands(p: Point, psi: float, goal: Point, goal_radius: float) -> bool:
    """A tow along `psi` that leaves its bundle up to LAND_ALONG short or long of `p` (and LAND_ACROSS off
    its line) still leaves it inside the goal."""
    ux, uy = math.cos(psi), math.sin(psi)
    return max(math.dist((p[0] + e * ux, p[1] + e * uy), goal) for e in (-LAND_ALONG, LAND_ALONG)) <= \
        goal_radius - LAND_ACROSS


def _turns(way: Sequence[Point], psi: float) -> float:
    hs = [heading_to(a, b) for a, b in zip(way[:-1], way[1:], strict=True)]
    return round(sum(abs(wrap(b - a)) for a, b in zip(hs[:-1], hs[1:], strict=True)), 3)


def wind_end(bundle: Point, heading: float, radius: float) -> Point:
    """Where the transfer's CCW winding round `bundle` at `radius` leaves the car facing `heading` (its tow
    starts there: `radius` to the right of the bundle)."""
    return (bundle[0] + radius * math.sin(heading), bundle[1] - radius * math.cos(heading))


def _unhook_way(end: Point, psi: float, geo: TowGeometry) -> list[Point]:
    """The car's centre line through the transfer's unhook (release_back, half a circle at lock to the
    right, drive_off back), as a polyline."""
    b = (end[0] - geo.release_back * math.cos(psi), end[1] - geo.release_back * math.sin(psi))
    rx, ry = math.cos(psi - math.pi / 2), math.sin(psi - math.pi / 2)
    c = (b[0] + geo.lock_radius * rx, b[1] + geo.lock_radius * ry)
    arc = [(c[0] - geo.lock_radius * math.cos(psi - math.pi / 2 + a), c[1] - geo.lock_radius * math.sin(psi - math.pi / 2 + a))
           for a in np.linspace(0.0, -math.pi, 7)]
    e = arc[-1]       # transfer's drive off at its shortest (park_distance shortens it to keep off objects)
    return [end, b, *arc, (e[0] - geo.drive_off * math.cos(psi), e[1] - geo.drive_off * math.sin(psi))]


def _poly_gap(q: Point, way: Sequence[Point]) -> float:
    return min(_seg_gap(q, a, b) for a, b in zip(way[:-1], way[1:], strict=True))


def _sample(way: Sequence[Point], step: float = 0.1) -> np.ndarray:
    pts = []
    for a, b in zip(way[:-1], way[1:], strict=True):
        n = max(2, int(math.dist(a, b) / step) + 1)
        pts.append(np.linspace(a, b, n))
    return np.vstack(pts)


def delivery_point(bundle: Point, goal: Point, delivered: tuple[Point, ...], lag: float,
                   clear: float = 0.2, reach: float = 0.22) -> Point:
    """Where to tow a bundle into a goal that already holds `delivered` objects: the goal centre, or the
    point at most `reach` across the tow line from it whose tow keeps the car `clear` of them.

    Why: the tow drives the car straight through its delivery point and `lag` beyond it; aimed at the
    centre again, the second delivery into a goal shoves the first one out (paper_f3, issue 33: o2 out
    of g1 by 0.5 m when o5 came in, o9 out of g3 when o7 did). `clear` is half a car width (0.065 m) plus
    an object radius (0.075 m) plus 6 cm of tracking. The fleet now uses `delivery_slot` (a way in and out,
    with turns when no straight tow is clear); this straight-tow rule is kept for callers that need it."""
    if not delivered:
        return goal
    th = heading_to(bundle, goal) if math.dist(bundle, goal) > 1e-6 else 0.0
    nx, ny = -math.sin(th), math.cos(th)
    best: tuple[float, Point] | None = None
    for d in (0.0, 0.05, 0.1, 0.13, 0.16, 0.19, reach):
        for sgn in (1.0, -1.0):
            p = (goal[0] + sgn * d * nx, goal[1] + sgn * d * ny)
            h = heading_to(bundle, p)                  # the car drives at p and on past it (transfer's tow)
            end = (p[0] + lag * math.cos(h), p[1] + lag * math.sin(h))
            gap = min(_seg_gap(q, bundle, end) for q in delivered)
            if gap >= clear:
                return p
            if best is None or gap > best[0] + 1e-9:
                best = (gap, p)
    assert best is not None
    return best[1]


def _seg_gap(p: Point, a: Point, b: Point) -> float:
    ax, ay = b[0] - a[0], b[1] - a[1]
    L2 = ax * ax + ay * ay
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay) / L2))
    return math.hypot(p[0] - a[0] - t * ax, p[1] - a[1] - t * ay)


def heading_to(a: Point, b: Point) -> float:
    """Bearing (rad) from a to b."""
    return math.atan2(b[1] - a[1], b[0] - a[0])


def transit(robot: Pose, site: Point, script_id: int, lim: CarLimits | None = None,
            heading: float | None = None, clear: Clearance | None = None) -> Compiled:
    """TRANSIT: drive (Dubins) to `site`, arriving along the straight line from where the car is."""
    lim = lim or CarLimits()
    h = heading if heading is not None else heading_to(robot[:2], site)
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
             geo: TowGeometry | None = None, target: int = -1, clear: Clearance | None = None,
             keep_out: tuple[tuple[float, float, float], ...] = (), via: Sequence[Point] = ()) -> Compiled:
    """TRANSFER by one car (hil/README "Hook" recipe): hook, tow to `goal`, unhook and drive off (its end
    also off the discs `keep_out`: where another car will tow after it). With `via` (a DeliverySlot's) the
    tow runs through the points `via` first and turns at the last onto the line into `goal`.

    u-: Dubins to a point `lead_in` before the wind circle, then straight onto it (the tail lies
    straight behind the car). Hook: arm, circle the bundle CCW at `wind_radius` until the end buckles
    (END_HOOKED; about 2 pi + 1 rad). The entry angle is chosen so the car faces the goal after that
    much circling. Tow: straight for the point `tow_lag` beyond the goal (the bundle trails that far
    behind the car). Unhook: disarm, reverse, half a circle at lock against the winding, drive off.
    """
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    r = geo.wind_radius
    aim = via[0] if via else goal
    th = heading_to(bundle, aim) if math.dist(bundle, aim) > 1e-6 else robot[2]
    wrap_angle = TWO_PI + geo.hook_extra
    phi0 = th - math.pi / 2 - geo.hook_extra           # start angle on the circle (CCW winding)
    if clear is not None:                               # keep u- off the bundle too
        clear = replace(clear, avoid=clear.avoid + ((bundle[0], bundle[1], r + 0.1),))
    best: tuple[float, float, float] | None = None
    for k in (0, 1, -1, 2, -2, 3, -3, 4, -4, 5, -5, 6):   # turn the entry until u- and the lead-in keep clear
        phi = phi0 + k * math.pi / 6
        h = phi + math.pi / 2
        start = (bundle[0] + r * math.cos(phi), bundle[1] + r * math.sin(phi), wrap(h))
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
        start = (bundle[0] + r * math.cos(phi), bundle[1] + r * math.sin(phi), wrap(h))
        pre = (start[0] - geo.lead_in * math.cos(h), start[1] - geo.lead_in * math.sin(h), start[2])
    segs, poses, length = approach(robot, pre, lim, clear=clear)
    phases = ["u-"] * len(segs)
    segs.append(S.Segment(S.LINE, lim.speed, END_DISTANCE, segment_timeout(geo.lead_in, lim.speed, lim), 0.0,
                          start[0], start[1]))
    poses.append(start)
    phases.append("u-")
    length += geo.lead_in
    pose: Pose = _seg_pose(segs, poses, phases, start, Move("hook", arm=1), lim, "hook")
    # the planned winding first (an ARC round the bundle: it ends facing the goal even when the end buckles
    # early), then on until the hall sensor reads hooked (at most `wind_margin` turns more). Ending the
    # winding at the buckle left the car facing anywhere, and the tow's LINE then turned it round at lock
    # on whichever side pure pursuit chose: next to a wall into the wall (paper_f3's o7, 0.4 m off it)
    # an entry turned off phi0 (to keep u- clear) winds the matching amount more or less, so the winding
    # still ends at phi0 + hook_extra facing the goal; at least 2 pi + hook_extra - pi/6 (buckle)
    sweep = wrap_angle + (phi0 - phi) % TWO_PI
    if sweep - TWO_PI > wrap_angle - math.pi / 6 + 1e-9:
        sweep -= TWO_PI
    segs.append(S.Segment(S.ARC, lim.speed, END_DISTANCE, segment_timeout(sweep * r, lim.speed, lim),
                          sweep, bundle[0], bundle[1]))
    pose = (bundle[0] + r * math.cos(phi0 + geo.hook_extra), bundle[1] + r * math.sin(phi0 + geo.hook_extra), wrap(th))
    poses.append(pose)
    phases.append("hook")
    to = segment_timeout(geo.wind_margin * TWO_PI * r, lim.speed, lim)
    segs.append(S.Segment(S.WIND, lim.speed, END_HOOKED, to, geo.wind_margin, bundle[0], bundle[1], r))
    poses.append(pose)
    phases.append("hook")
    lag = tow_lag(geo)
    tow_len = 0.0
    for v in via:
        d1 = math.dist(pose[:2], v)
        h1 = heading_to(pose[:2], v) if d1 > 1e-6 else th
        segs.append(S.Segment(S.LINE, geo.tow_speed, END_DISTANCE, segment_timeout(d1, geo.tow_speed, lim), 0.0,
                              v[0], v[1]))
        pose = (v[0], v[1], h1)
        poses.append(pose)
        phases.append("tow")
        tow_len += d1
    d = math.dist(pose[:2], goal)
    tdir = heading_to(pose[:2], goal) if d > 1e-6 else th
    tow_end = (goal[0] + lag * math.cos(tdir), goal[1] + lag * math.sin(tdir), tdir)
    tow_len += d + lag
    segs.append(S.Segment(S.LINE, geo.tow_speed, END_DISTANCE, segment_timeout(tow_len, geo.tow_speed, lim), 0.0,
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
        off = park_distance(pose, off, geo.drive_off, replace(clear, avoid=clear.avoid + keep_out))
    pose = _seg_pose(segs, poses, phases, pose, Move("line", length=float(off)), lim, "unhook")
    return Compiled(S.Script(script_id, segs, target=target), tuple(poses), length + tow_len, tuple(phases))


# A car parked after its delivery stands this much farther from the objects and cars it must keep off than
# a passing car: nearer than the wind circle (0.233 m) + its half diagonal (0.128 m) it stands inside the
# next hook round that object (a random instance, seed 3: a car parked 0.2 m from o3 was wound in with it
# and both cars stalled for the rest of the run).
PARK_EXTRA = 0.15
# ... and stands this much farther inside the fence than the approaches keep: the next step's u- starts
# with an arc at steering lock, and a car parked facing the wall at the fence margin had no room for it
# (geofence breaches on the first segment, random instances seeds 12 and 14).
PARK_WALL = 0.30


def park_distance(pose: Pose, longest: float, shortest: float, clear: Clearance) -> float:
    """How far to drive off (from `longest` down to `shortest`): the end inside the fence first, then
    PARK_WALL inside it, then off the objects and cars by PARK_EXTRA more than `clear` keeps, then the
    drive itself clear; the longest of equals (the tail end well clear of the delivered bundle)."""
    park = replace(clear, avoid=tuple((x, y, r + PARK_EXTRA) for x, y, r in clear.avoid))
    fence = replace(clear, avoid=())
    room = replace(fence, margin=clear.margin + PARK_WALL)
    best: tuple[float, float, float, float, float] | None = None
    for d in np.linspace(longest, shortest, 6):
        end = np.array([(pose[0] + d * math.cos(pose[2]), pose[1] + d * math.sin(pose[2]))])
        line = np.linspace(pose[:2], end[0], 12)
        key = (fence.cost(end), room.cost(end), park.cost(end), clear.cost(line), -float(d))
        if best is None or key < best:
            best = key
    assert best is not None
    return -best[-1]


# Two cars whose centres are this close touch (car length 0.22 m plus tracking): a car driving on into the
# other only stalls, and every later script's first segment times out (random instances, seeds 2 and 3:
# two cars met nose to nose and failed seven scripts in a row where they stood). JAM_BACK: how far a car
# with the other ahead of it reverses before the step is compiled from where it then stands.
JAM_DISTANCE = 0.30
JAM_BACK = 0.30


def jammed(poses: Mapping[str, Pose], partners: Sequence[tuple[str, str]] = ()) -> list[str]:
    """Cars touching another car that lies ahead of them (within 60 deg of the heading): they back off
    first. Docked `partners` stand abreast on purpose and are left alone."""
    out: list[str] = []
    pairs = {frozenset(p) for p in partners}
    for a, pa in poses.items():
        for b, pb in poses.items():
            d = math.dist(pa[:2], pb[:2])
            if a == b or d >= JAM_DISTANCE or frozenset((a, b)) in pairs:
                continue
            if (pb[0] - pa[0]) * math.cos(pa[2]) + (pb[1] - pa[1]) * math.sin(pa[2]) > 0.5 * d:
                out.append(a)
                break
    return out


def back_off(pose: Pose, script_id: int, lim: CarLimits | None = None, geo: TowGeometry | None = None,
             distance: float = JAM_BACK) -> Compiled:
    """Reverse straight back `distance` m (the tail trails under the car; cars do not collide with tails)."""
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    segs: list[S.Segment] = []
    poses: list[Pose] = []
    phases: list[str] = []
    _seg_pose(segs, poses, phases, pose, Move("line", speed=-geo.release_speed, length=distance), lim, "unjam")
    return Compiled(S.Script(script_id, segs), tuple(poses), distance, tuple(phases))


def release(pose: Pose, script_id: int, lim: CarLimits | None = None, geo: TowGeometry | None = None) -> Compiled:
    """Let go of a hooked object where the car stands: the transfer's unhook (disarm, reverse, half a circle
    at lock against the CCW winding) and a short run to pull the loop off.

    Why: a transfer that failed after its hook leaves the object on the car's tail, and a re-plan from the
    tracked world (which knows no hooks) sent another car to hook it while the first still held it (random
    instance seed 3: both stalled beside it for the rest of the run)."""
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    segs: list[S.Segment] = []
    poses: list[Pose] = []
    phases: list[str] = []
    p = _seg_pose(segs, poses, phases, pose, Move("hook", arm=0), lim, "unhook")
    p = _seg_pose(segs, poses, phases, p, Move("line", speed=-geo.release_speed, length=geo.release_back), lim, "unhook")
    p = _seg_pose(segs, poses, phases, p, Move("arc", speed=geo.unwind_speed, sweep=-math.pi, radius=geo.lock_radius),
                  lim, "unhook")
    _seg_pose(segs, poses, phases, p, Move("line", length=geo.drive_off), lim, "unhook")
    return Compiled(S.Script(script_id, segs), tuple(poses), geo.release_back + math.pi * geo.lock_radius + geo.drive_off,
                    tuple(phases))


def split(hold: Pose, drive: Pose, ids: tuple[int, int], lim: CarLimits | None = None,
          geo: TowGeometry | None = None) -> dict[str, Compiled]:
    """SPLIT: one car holds, the other drives `split_distance` away until undocked."""
    lim, geo = lim or CarLimits(), geo or TowGeometry()
    to = segment_timeout(geo.split_distance, lim.speed, lim)
    h = S.Segment(S.SPLIT, 0.0, END_UNDOCKED, to, 0.0, z=geo.split_distance)
    d = S.Segment(S.SPLIT, lim.speed, END_UNDOCKED, to, 1.0, z=geo.split_distance)
    end = (drive[0] + geo.split_distance * math.cos(drive[2]), drive[1] + geo.split_distance * math.sin(drive[2]),
           drive[2])
    return {"hold": Compiled(S.Script(ids[0], [h], role=ROLE_ANCHOR), (hold,), 0.0, ("split",)),
            "drive": Compiled(S.Script(ids[1], [d], role=ROLE_FOLLOWER), (end,), geo.split_distance, ("split",))}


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
    d_segs = [S.Segment(S.SPLIT, v, END_UNDOCKED, segment_timeout(geo.split_reach, v, lim), 1.0, z=geo.split_reach),
              S.Segment(S.SPLIT, v, END_DISTANCE, segment_timeout(geo.split_after, v, lim), 1.0, z=geo.split_after)]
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

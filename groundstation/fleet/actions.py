"""Thin adapter: one MOCCT plan action (groundstation/mocct/plan.py `Action`) -> scripts per car.

An action has `robots`, `op` (transit | transfer | dock | split), `from_site`, `to_site`,
`objects` and `path` (site positions; for a multi-site bundle the hull tour, then the goal).
Two-robot actions come back as a coordinated group for `Dispatcher.dispatch_group`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from groundstation.fleet import fence as F
from groundstation.fleet import scripts as FS
from groundstation.fleet.traffic import stagger
from groundstation.geometry import Point, Pose
from groundstation.mocct import docking as D
from groundstation.mocct import recipes as R
from groundstation.planning import validity as V
from protocol import script as S


class ActionLike(Protocol):
    robots: tuple[str, ...]
    op: str
    from_site: str
    to_site: str
    objects: tuple[str, ...]
    path: Sequence[Point]


CAR_HALF = 0.11        # m: half a car length (a car centre this far off a wall touches it)
SHORT_ENTRY = 0.4      # m: the pair's run-in to a cluster when the default (TowGeometry.entry_gap) hits a wall


@dataclass(frozen=True)
class CompiledAction:
    """Scripts per car for one action; `group` is set when they must start together."""

    op: str
    scripts: dict[str, FS.Compiled]
    group: str | None
    wave: int = 0                    # dispatched once every action of the earlier waves has finished
    source: ActionLike | None = None  # set: compile this action again from the poses at dispatch time


def bundle_circle(points: Sequence[Point], object_radius: float, geo: R.TowGeometry) -> tuple[Point, float]:
    """Centre and wind radius that encloses a bundle of objects at `points`."""
    cx = sum(p[0] for p in points) / len(points)
    cy = sum(p[1] for p in points) / len(points)
    spread = max(math.dist((cx, cy), p) for p in points)
    return (cx, cy), max(geo.wind_radius, spread + object_radius + 0.05)


def compile_action(action: ActionLike, poses: Mapping[str, Pose], sysids: Mapping[str, int],
                   new_id: Callable[[], int], lim: FS.CarLimits | None = None, geo: R.TowGeometry | None = None,
                   target_tags: Mapping[str, int] | None = None, object_radius: float = 0.075,
                   label: str = "") -> CompiledAction:
    """Scripts for every car of `action`, from the cars' current `poses`."""
    lim, geo = lim or FS.CarLimits(), geo or R.TowGeometry()
    robots, op = tuple(action.robots), action.op.lower()
    missing = [r for r in robots if r not in poses]
    if missing:
        raise ValueError(f"no current pose for {', '.join(missing)}; track the car before dispatching")
    path = [tuple(p) for p in action.path]
    if not path:
        raise ValueError(f"{op} action from {action.from_site} to {action.to_site} has an empty path")
    goal = (float(path[-1][0]), float(path[-1][1]))
    group = f"{label or op}:{'+'.join(robots)}:{action.from_site}->{action.to_site}" if len(robots) == 2 else None
    tag = -1
    if target_tags and action.objects:
        tag = int(target_tags.get(action.objects[0], -1))
    if op == "transit" and len(robots) == 1:
        return CompiledAction(op, {robots[0]: R.transit(poses[robots[0]], goal, new_id(), lim)}, None)
    if op in ("transit", "transfer") and len(robots) == 2:
        lead, foll = robots
        out = D.pair_tow((poses[lead], poses[foll]), goal, ids=(new_id(), new_id()), lim=lim, geo=geo)
        return CompiledAction(op, {lead: out["leader"], foll: out["follower"]}, group)
    if op == "transfer":
        sources = path[:-1] if len(path) > 1 else path
        centre, radius = bundle_circle(sources, object_radius, geo)
        g = R.TowGeometry(radius, geo.wind_turns, geo.tail_length, geo.dock_radius, geo.pair_offset,
                          geo.split_distance)
        comp = R.transfer(poses[robots[0]], centre, goal, new_id(), lim, g, target=tag)
        return CompiledAction(op, {robots[0]: comp}, None)
    if op == "dock" and len(robots) == 2:
        a, f = robots
        out = D.dock(poses[a], poses[f], ids=(new_id(), new_id()), lim=lim, geo=geo)
        return CompiledAction(op, {a: out["anchor"], f: out["follower"]}, group)
    if op == "split" and len(robots) == 2:
        leaving, staying = robots
        out = R.split(poses[staying], poses[leaving], ids=(new_id(), new_id()), lim=lim, geo=geo)
        return CompiledAction(op, {staying: out["hold"], leaving: out["drive"]}, group)
    raise ValueError(f"cannot compile MOCCT action {op!r} for {len(robots)} robot(s); "
                     "expected transit/transfer (1 or 2), dock (2) or split (2)")


@dataclass(frozen=True)
class StepContext:
    """What the step compiler knows of the world: tracked object positions, arena, tail lengths."""

    objects: Mapping[str, Point]
    arena_half: tuple[float, float]
    tail_length: Mapping[str, float]
    object_radius: float = 0.075
    wall_margin: float = 0.45        # the cars' geofence (FENCE_Y 2.135 m) lies inside a 5 m arena's walls
    recompile_pair: bool = False     # compile a pair transfer after its dock from the real poses (experimental)
    obstacles: tuple[tuple[Point, ...], ...] = ()      # static polygons every approach keeps clear of
    fence: tuple[float, float] | None = None           # the cars' FENCE_X, FENCE_Y (None: the firmware defaults)
    fence_margin: float = F.FENCE_MARGIN               # paths keep this far inside the fence (fence.py says why)
    goal_radius: Mapping[str, float] | None = None     # goal id -> radius (an object is AT it within; default 0.30)

    def keep_inside(self, avoid: tuple[tuple[float, float, float], ...] = (),
                    obstacles: tuple[tuple[Point, ...], ...] = ()) -> V.Clearance:
        """Where a transit, dock or transfer may drive: the walls less `wall_margin` and the fence less
        `fence_margin` (fence.plan_box), off the discs `avoid` and the `obstacles`."""
        box = F.plan_box(self.arena_half, self.wall_margin, self.fence, self.fence_margin)
        return V.Clearance(box, margin=0.0, avoid=avoid, obstacles=obstacles)

    @property
    def fenced_half(self) -> tuple[float, float]:
        """The arena half sizes the free dock spot (mocct/docking.choose_dock) is given: its own wall margin
        off them is the plan box, so dock spots keep the fence margin too. Why: the soak's and the fault
        matrix's fence stops were breaches in dock scripts, whose spots kept only 0.085 m inside FENCE_Y. The
        sweep's heading search keeps the arena (it bounds the V and the loaded turn with its own margins):
        given this box too, paper_f2's and paper_f2b's clusters by the walls found no sweep that fit."""
        box = F.plan_box(self.arena_half, self.wall_margin, self.fence, self.fence_margin)
        return (box[0] + self.wall_margin, box[1] + self.wall_margin)


TOW_LANE = 0.35      # m: a car parks this far off another car's tow line (half a car diagonal + the chain's swing)


def _clearance(ctx: StepContext, skip: Sequence[str], cars: Sequence[Pose] = ()) -> V.Clearance:
    """Stay inside the fence, off every object but `skip`, and off the (parked) `cars`."""
    avoid = tuple((p[0], p[1], ctx.object_radius + 0.2) for o, p in ctx.objects.items() if o not in skip)
    avoid += tuple((c[0], c[1], 0.4) for c in cars)
    return ctx.keep_inside(avoid, ctx.obstacles)


def compile_step(step: Sequence[ActionLike], poses: Mapping[str, Pose], sysids: Mapping[str, int],
                 new_id: Callable[[], int], ctx: StepContext, lim: FS.CarLimits | None = None,
                 geo: R.TowGeometry | None = None, target_tags: Mapping[str, int] | None = None,
                 label: str = "") -> list[CompiledAction]:
    """One joint step of a MOCCT plan -> scripts, using the tracked world rather than the plan's sites.

    Why: a TRANSIT onto an object site would drive over the object, so a car's transit is merged into
    its next action (a transfer's own approach, or the drive to its docking pose); transfers wind round
    where the objects are now; a pair transfer docks and sweeps the cluster (hil/README recipes).
    """
    job = _Step(tuple(step), dict(poses), sysids, new_id, ctx, lim or FS.CarLimits(), geo or R.TowGeometry(),
                target_tags or {}, label)
    out: list[CompiledAction] = []
    for i, a in enumerate(job.acts):
        robots, op = tuple(a.robots), a.op.lower()
        if op == "transit" and len(robots) == 1 and any(robots[0] in b.robots and b.op.lower() in ("transfer", "dock")
                                                        for b in job.acts[i + 1:]):
            continue                                   # merged into the car's next action
        if op == "transfer" and len(robots) == 1:
            new = job.transfer(a)
        elif op == "dock" and len(robots) == 2:
            new = job.dock(a, i)
        elif op == "transfer" and len(robots) == 2:
            new = [job.pair_transfer(a, i)]
        elif op == "split" and len(robots) == 2:
            leaving, staying = robots
            sp = R.split_run(job.cur[staying], job.cur[leaving], (new_id(), new_id()), job.lim, job.geo)
            new = [CompiledAction(op, {staying: sp["hold"], leaving: sp["drive"]}, job.group(a))]
        else:
            new = [job.other(a)]
        out += new
        for ca in new:
            for c, comp in ca.scripts.items():
                if comp.poses:
                    job.cur[c] = comp.poses[-1]
    return stagger(out, poses)           # cars whose paths would meet run in turn (fleet/traffic.py)


@dataclass
class _Step:
    """What `compile_step` works with while it goes through a step's actions (`cur`: each car's pose
    after the actions compiled so far)."""

    acts: tuple[ActionLike, ...]
    cur: dict[str, Pose]
    sysids: Mapping[str, int]
    new_id: Callable[[], int]
    ctx: StepContext
    lim: FS.CarLimits
    geo: R.TowGeometry
    tags: Mapping[str, int]
    label: str

    def group(self, a: ActionLike) -> str:
        return f"{self.label or a.op.lower()}:{'+'.join(a.robots)}:{a.from_site}->{a.to_site}"

    def tag(self, a: ActionLike) -> int:
        return int(self.tags.get(a.objects[0], -1)) if a.objects else -1

    def transfer(self, a: ActionLike) -> list[CompiledAction]:
        """One car hooks the bundle where it lies now and tows it to the goal (two cars into one goal:
        both hook, then they tow in turn, each to its own side of the goal)."""
        ctx, geo, car = self.ctx, self.geo, a.robots[0]
        pts = [ctx.objects[o] for o in a.objects if o in ctx.objects] or [tuple(p) for p in a.path[:-1]]
        centre, radius = bundle_circle(pts, ctx.object_radius, geo)
        g = replace(geo, wind_radius=radius, tail_length=ctx.tail_length.get(car, geo.tail_length))
        goal = (float(a.path[-1][0]), float(a.path[-1][1]))
        same = [b for b in self.acts if b.op.lower() == "transfer" and len(b.robots) == 1 and b.to_site == a.to_site]
        rad = (ctx.goal_radius or {}).get(a.to_site, 0.30)
        there = tuple(p for o, p in ctx.objects.items() if o not in a.objects and math.dist(p, goal) < rad + 0.05)
        second: list[Point] = []            # the second car's tow, when two cars tow into this goal in turn
        via: tuple[Point, ...] = ()
        if len(same) == 2 and not there:
            # an empty goal, two cars: the second passes the first object instead of ramming it
            c2, g2 = _centre_of(same[1], ctx), goal
            ref = R.heading_to(c2, goal)    # offsets across the second car's line
            sd = geo.deliver_offset * (1.0 if same.index(a) == 0 else -1.0)
            goal = (goal[0] - sd * math.sin(ref), goal[1] + sd * math.cos(ref))
            second = [c2, g2]
        else:
            # a slot in the goal whose way in and out keeps clear of what an earlier step delivered there
            # (and, for the second of two cars towing into it in this step, of the first one's slot)
            # ... inside the fence and off the other cars where they stand (a car parked after its delivery)
            fence = ctx.keep_inside(tuple((c[0], c[1], 0.4) for r, c in self.cur.items() if r not in
                                          {b.robots[0] for b in (same if len(same) == 2 else [a])}))
            slots: list[R.DeliverySlot] = []
            for b in (same if len(same) == 2 else [a]):
                gb = replace(geo, tail_length=ctx.tail_length.get(b.robots[0], geo.tail_length))
                cb = _centre_of(b, ctx)
                gb = replace(gb, wind_radius=bundle_circle([cb], ctx.object_radius, geo)[1]) if b is not a else g
                slots.append(R.delivery_slot(cb, goal, there + tuple(sl.point for sl in slots), R.tow_lag(gb), rad,
                                             ctx.object_radius, fence=fence, geo=gb))
            mine = slots[same.index(a)] if len(same) == 2 else slots[0]
            goal, via = mine.point, mine.via
            if len(same) == 2:
                s2 = slots[1]
                lag2 = R.tow_lag(replace(geo, tail_length=ctx.tail_length.get(same[1].robots[0], geo.tail_length)))
                second = [_centre_of(same[1], ctx), *s2.via,
                          (s2.point[0] + lag2 * math.cos(s2.heading), s2.point[1] + lag2 * math.sin(s2.heading))]
        keep: tuple[tuple[float, float, float], ...] = ()
        if len(same) == 2 and same.index(a) == 0:
            # the first car parks while the second still tows into the goal: off that tow's way (a car
            # parked on it was rammed and both stalled for the rest of the run, random instance seed 2)
            for p0, p1 in zip(second[:-1], second[1:], strict=True):
                n = max(2, int(math.dist(p0, p1) / 0.15) + 1)
                keep += tuple((p0[0] + (p1[0] - p0[0]) * t, p0[1] + (p1[1] - p0[1]) * t, TOW_LANE)
                              for t in (k / (n - 1) for k in range(n)))
        comp = R.transfer(self.cur[car], centre, goal, self.new_id(), self.lim, g, target=self.tag(a),
                          clear=_clearance(ctx, a.objects, [self.cur[r] for r in self.cur if r != car]),
                          keep_out=keep, via=via)
        if len(same) != 2:
            return [CompiledAction(a.op.lower(), {car: comp}, None)]
        hook, deliver = _split_at_tow(comp, self.new_id())
        return [CompiledAction(a.op.lower(), {car: hook}, None, 0),
                CompiledAction(a.op.lower(), {car: deliver}, None, 1 + same.index(a))]

    def dock(self, a: ActionLike, i: int) -> list[CompiledAction]:
        """Dock a pair: in place (`compile_action`), or, when the pair transfers a cluster next, where
        the sweep starts (both cars' transits, then the follower's run along the anchor's real tail)."""
        robots = tuple(a.robots)
        nxt = next((b for b in self.acts[i + 1:] if b.op.lower() == "transfer" and tuple(b.robots) == robots), None)
        if nxt is None:
            return [compile_action(a, self.cur, self.sysids, self.new_id, self.lim, self.geo, self.tags,
                                   self.ctx.object_radius, self.label)]
        anchor, foll = robots
        cur, lim, ids = self.cur, self.lim, self.new_id
        sw = _sweep(nxt, self.ctx, self.geo, robots, (cur[anchor], cur[foll]))
        g = replace(self.geo, tail_length=self.ctx.tail_length.get(anchor, self.geo.tail_length))
        tr = D.dock_transits(cur[anchor], cur[foll], sw, (ids(), ids()), lim, g, _clearance(self.ctx, (), [cur[foll]]))
        # lay the follower's run along where the anchor's tail will really lie
        end = D.predict_tail_end(FS.sample_script(cur[anchor], tr["anchor"].script), g.tail_length)
        sw = D.with_tail(sw, D.tail_frame(sw.anchor, end, g.tail_length), g.tail_length, g)
        tr = D.dock_transits(cur[anchor], cur[foll], sw, (tr["anchor"].script.script_id, ids()), lim,
                             g, _clearance(self.ctx, (), [cur[foll]]))
        # the follower sets off once the anchor waits in place (one group: no head-on meeting)
        dk = D.dock_run(sw, (ids(), ids()), lim, g)
        fsegs = list(tr["follower"].script.segments) + list(dk["follower"].script.segments)
        hold = S.Segment(S.HOLD, 0.0, FS.END_DOCKED, sum(s.timeout for s in fsegs) + 5.0)
        a_c = FS.Compiled(S.Script(dk["anchor"].script.script_id, [hold], role=FS.ROLE_ANCHOR),
                          dk["anchor"].poses, 0.0, ("dock",))
        f_c = FS.Compiled(S.Script(dk["follower"].script.script_id, fsegs, role=FS.ROLE_FOLLOWER),
                          tr["follower"].poses + dk["follower"].poses,
                          tr["follower"].approach_length, tr["follower"].phases + dk["follower"].phases)
        return [CompiledAction("transit", {anchor: tr["anchor"]}, None),
                CompiledAction(a.op.lower(), {anchor: a_c, foll: f_c}, self.group(a))]

    def pair_transfer(self, a: ActionLike, i: int) -> CompiledAction:
        """The docked pair sweeps the cluster to the goal."""
        anchor, foll = tuple(a.robots)
        ctx = self.ctx
        g = replace(self.geo, tail_length=ctx.tail_length.get(anchor, self.geo.tail_length))
        # the docked pair's formation keeps its V of chain off every object it is not sweeping
        keep = tuple((p[0], p[1], 0.45) for o, p in ctx.objects.items() if o not in a.objects)
        fence = ctx.keep_inside(keep)
        ids = (self.new_id(), self.new_id())
        pt = _pair_transfer(a, ctx, g, self.lim, (self.cur[anchor], self.cur[foll]), ids, self.tag(a), fence)
        docked_here = any(b.op.lower() == "dock" and tuple(b.robots) == tuple(a.robots) for b in self.acts[:i])
        # after a dock of this step it may be compiled again from where the docked cars really are
        # (StepContext.recompile_pair); by default it runs as compiled from the predicted poses
        defer = docked_here and ctx.recompile_pair
        return CompiledAction(a.op.lower(), {anchor: pt["anchor"], foll: pt["follower"]}, self.group(a),
                              1 if defer else 0, a if defer else None)

    def other(self, a: ActionLike) -> CompiledAction:
        """Any other action as `compile_action` has it; a solo transit keeps clear of the objects."""
        ca = compile_action(a, self.cur, self.sysids, self.new_id, self.lim, self.geo, self.tags,
                            self.ctx.object_radius, self.label)
        if a.op.lower() == "transit" and len(a.robots) == 1:
            car = a.robots[0]
            ca = CompiledAction("transit", {car: R.transit(self.cur[car], (float(a.path[-1][0]), float(a.path[-1][1])),
                                ca.scripts[car].script.script_id, self.lim, clear=_clearance(self.ctx, ()))}, None)
        return ca


def _sweep(a: ActionLike, ctx: StepContext, geo: R.TowGeometry, robots: tuple[str, ...],
           cars: tuple[Pose, Pose] | None = None) -> D.PairSweep:
    pts = [ctx.objects[o] for o in a.objects if o in ctx.objects] or [tuple(p) for p in a.path[:-1]]
    goal = (float(a.path[-1][0]), float(a.path[-1][1]))
    tail = ctx.tail_length.get(robots[0], geo.tail_length)
    keep = tuple(p for o, p in ctx.objects.items() if o not in a.objects)
    others = keep
    if cars is not None:
        others += (cars[1][:2],)                # the follower waits parked while the anchor gets in place
    return D.pair_sweep(pts, goal, tail, ctx.object_radius, geo, ctx.arena_half, cars=cars, others=others,
                        free_dock=True, keep_off=keep, dock_half=ctx.fenced_half)


def _centre_of(a: ActionLike, ctx: StepContext) -> Point:
    pts = [ctx.objects[o] for o in a.objects if o in ctx.objects] or [tuple(p) for p in a.path[:-1]]
    return (sum(p[0] for p in pts) / len(pts), sum(p[1] for p in pts) / len(pts))


def _split_at_tow(comp: FS.Compiled, second_id: int) -> tuple[FS.Compiled, FS.Compiled]:
    """A transfer as two scripts: approach + hook, then tow + release (so deliveries can take turns)."""
    k = comp.phases.index("tow")
    s = comp.script
    one = FS.Compiled(S.Script(s.script_id, list(s.segments[:k]), target=s.target, role=s.role),
                     comp.poses[:k], comp.approach_length, comp.phases[:k])
    two = FS.Compiled(S.Script(second_id, list(s.segments[k:]), target=s.target, role=s.role),
                     comp.poses[k:], 0.0, comp.phases[k:])
    return one, two


def _pair_transfer(a: ActionLike, ctx: StepContext, geo: R.TowGeometry, lim: FS.CarLimits, cars: tuple[Pose, Pose],
                   ids: tuple[int, int], tag: int, fence: V.Clearance) -> dict[str, FS.Compiled]:
    """The pair transfer at the first sweep heading whose whole drive (formation to the cluster, sweep,
    turn for the goal) keeps inside the fence from where the cars are; else the least bad one."""
    pts = [ctx.objects[o] for o in a.objects if o in ctx.objects] or [tuple(p) for p in a.path[:-1]]
    goal = (float(a.path[-1][0]), float(a.path[-1][1]))
    bare = replace(fence, avoid=())
    ranked = D.sweep_candidates(pts, goal, geo.tail_length, ctx.object_radius, geo, ctx.arena_half, True)

    def walled(pt: dict[str, FS.Compiled]) -> float:
        """How far a car's centre would get past the walls less half a car length (> 0: into a wall)."""
        lim_xy = np.asarray(ctx.arena_half) - CAR_HALF
        return max(float(np.max(np.abs(FS.sample_script(cars[i], pt[r].script)[:, :2]) - lim_xy))
                   for i, r in enumerate(("anchor", "follower")))

    if not ctx.recompile_pair:          # predicted poses: keep the preferred heading (measured 3/3 in the HIL) ...
        first = D.pair_transfer(cars, ranked[0][1], ids, lim, geo, target=tag, clear=fence)
        if walled(first) <= 0.0:
            return first
        # ... unless its drive runs the cars into a wall (paper_f2b: a cluster in a corner, the formation's
        # turn onto the entry 0.28 m past the west wall): then every heading, also with a shorter run-in
        ranked += D.sweep_candidates(pts, goal, geo.tail_length, ctx.object_radius,
                                     replace(geo, entry_gap=SHORT_ENTRY), ctx.arena_half, True)
    best: tuple[tuple[bool, float], dict[str, FS.Compiled]] | None = None
    for _, sw in ranked:
        pt = D.pair_transfer(cars, sw, ids, lim, geo, target=tag, clear=fence)
        bad = sum(bare.cost(FS.sample_script(cars[i], pt[r].script)[:, :2])
                  for i, r in enumerate(("anchor", "follower")))
        key = (walled(pt) > 0.0, bad)
        if best is None or key < best[0]:
            best = (key, pt)
        if key == (False, 0.0):
            break
    assert best is not None
    return best[1]

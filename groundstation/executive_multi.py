"""Multi-object executive: run a MOCCT plan step by step on the fleet, checking the tracked world.

Each joint step's actions are compiled from the cars' current (tracked) poses; actions of one car
are queued in order on the dispatcher (a car's predicted end pose seeds its next action), two-car
actions are coordinated groups started together. A step that SPLITs a docked pair runs the split
first (one group: one car holds, the other reverses until the hall sensors read undocked) and
compiles the rest of the step only then, from where the cars really are (a split ends wherever the
magnets parted); hall-sensor changes reported by the cars are logged as `hall` events. When a step
is done and the objects have come to rest, the tracked arrangement is compared with the plan; a step that ended differently makes the
executive re-plan from the tracked world (objects then count as being where they are), unless
the goal formula already holds in the tracked world (then the run is done: moving delivered objects
again could only undo it).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from groundstation.executive import EventSink, Outcome, Resync, RunExecutive, interruption
from groundstation.fleet import fence as F
from groundstation.fleet import scripts as FS
from groundstation.fleet.actions import CompiledAction, StepContext, compile_step
from groundstation.fleet.arming import Arming
from groundstation.fleet.dispatch import Job, ScriptIds
from groundstation.fleet.loop import Fleet
from groundstation.geometry import Pose
from groundstation.mocct import recipes as R
from groundstation.mocct.formula import START, parse_formula
from groundstation.scenario import Scenario

HALL_NAMES = {0: "free", 1: "hooked", 2: "docked"}
DIVERGED_M = 0.35       # an object off its plan site (not a goal) by more than this: the plan no longer holds


@dataclass(frozen=True)
class MultiConfig:
    settle_timeout: float = 4.0
    arm_timeout: float = 10.0
    clear_estop: bool = False         # force-arm: clears a latched emergency stop (an operator's decision)
    max_replans: int = 3
    max_recoveries: int = 12          # steps cut off by link loss / reboot / tracking loss, redone
    resync_timeout: float = 60.0
    steer_lock: float | None = 0.60   # rad, set as STEER_MAX on every car when arming (hil/README: the
    #                                   hook needs circles at lock, 0.233 m; the firmware default 0.45
    #                                   rad only allows 0.33 m circles, on which the end never buckles)
    wind_radius: float = 0.233        # single-object hook circle (m): at steering lock, the tightest the car
    #                                   drives; a 0.25 m circle needs 5 cm more tail (calibration/README.md)
    step_slack: float = 30.0          # s beyond the longest car's summed segment timeouts before a step is cut
    pose_wait: float = 10.0           # s a step waits for a fresh pose of every car before the run stops
    compile_in_thread: bool = False   # compile steps beside the loop (wall clock; never in the lockstep HIL)


def arrangement(sc: Scenario, poses: Mapping[str, Pose]) -> dict[str, int]:
    """Object id -> index of the goal whose arrival circle holds it (START when none)."""
    loc: dict[str, int] = {}
    for o in sc.objects:
        loc[o.id] = START
        p = poses.get(o.id)
        if p is None:
            continue
        for gi, g in enumerate(sc.goals):
            if math.hypot(p[0] - g.position[0], p[1] - g.position[1]) <= g.radius:
                loc[o.id] = gi
                break
    return loc


def formula_holds(sc: Scenario, poses: Mapping[str, Pose]) -> bool:
    f = parse_formula(sc.task.formula or "", {o.id: o.labels for o in sc.objects}, tuple(g.id for g in sc.goals))
    return f.holds(arrangement(sc, poses))


def split_groups(step: Any, poses: Mapping[str, Pose], ctx: StepContext, ids: ScriptIds,
                 lim: FS.CarLimits, geo: R.TowGeometry, label: str = "") -> list[CompiledAction]:
    """One coordinated SPLIT group per docked pair that parts in `step`.

    Why: the planner emits a split action per robot leaving its partner (both, when both go on solo),
    but a pair parts once: one car holds, the other (`R.split_pick`: the one whose reverse keeps off
    the objects and inside the fence) reverses until undocked.
    """
    out: list[CompiledAction] = []
    seen: set[frozenset[str]] = set()
    for a in step:
        if a.op.lower() != "split":
            continue
        pair = tuple(a.robots)
        if len(pair) != 2 or frozenset(pair) in seen:
            continue
        seen.add(frozenset(pair))
        cars = (poses[pair[0]], poses[pair[1]])
        fence = ctx.keep_inside()
        d = R.split_pick(cars, tuple(ctx.objects.values()), fence, geo, ctx.object_radius)
        drive, hold = pair[d], pair[1 - d]
        sp = R.split_run(poses[hold], poses[drive], (ids(), ids()), lim, geo)
        grp = f"{label or 'split'}:{'+'.join(pair)}:{a.from_site}->{a.to_site}"
        out.append(CompiledAction("split", {hold: sp["hold"], drive: sp["drive"]}, grp))
    return out


def already_delivered(sc: Scenario, step: Any, poses: Mapping[str, Pose]) -> tuple[list[Any], list[Any]]:
    """(the step without, the transfers) whose objects all lie inside their destination goal's circle now,
    with the transits and docks that only lead to them.

    Why: a re-plan from the tracked world knows no delivered state, so an object already in its goal is a
    start site near it and the plan "transfers" it for almost nothing; executed, the car winds round it
    inside the goal and its tail sweeps the objects delivered beside it out (random instance seed 2: four
    objects knocked out of g1 that way). Such a transfer's result already holds: it is not driven."""
    goals = {g.id: g for g in sc.goals}

    def inside(o: str, g: Any) -> bool:
        p = poses.get(o)
        return p is not None and math.hypot(p[0] - g.position[0], p[1] - g.position[1]) <= g.radius

    done = [a for a in step if a.op.lower() == "transfer" and a.to_site in goals and a.objects
            and all(inside(o, goals[a.to_site]) for o in a.objects)]
    units = [set(a.robots) for a in done]
    rest = [a for a in step if a not in done and not (a.op.lower() in ("transit", "dock")
                                                       and any(set(a.robots) <= u for u in units))]
    return rest, done


def missing_splits(step: Any, docked: Sequence[tuple[str, str]]) -> list[Any]:
    """SPLIT actions a step needs but does not have: a docked pair of which a car acts alone (or docks
    again) in `step` without the step splitting that pair first.

    Why: `replan_from` plans from the tracked world, where every car starts solo; after a step that left
    a pair docked, its solo actions would drag the partner along (the magnets hold up to 3 N).
    """
    from groundstation.mocct.plan import Action

    out = []
    for pair in docked:
        both = set(pair)
        if any(a.op.lower() == "split" and set(a.robots) == both for a in step):
            continue
        together = ("transit", "transfer")
        if any(both & set(a.robots) and not (set(a.robots) == both and a.op.lower() in together) for a in step):
            out.append(Action(tuple(pair), "split", "here", "here", (), [(0.0, 0.0)], 0.0))
    return out


def redock_after_delivery(step: Any, before: Any, docked: Sequence[tuple[str, str]]) -> list[Any]:
    """`step` with a SPLIT and a fresh DOCK for a docked pair that delivered a cluster in the step `before`
    and moves on together now (the plan keeps such a pair docked: no split cost, no dock cost).

    Why: the delivered cluster lies in the V of the joined chain; the pair driving on tows it out of the
    goal again (paper_f2b in the HIL: o1 and o5 delivered into g1, dragged 0.9 m out by the pair's transit
    to o2). Splitting (one car holds, the other reverses) leaves the cluster, measured 0.1 m; the pair
    then docks again where its next sweep starts."""
    from groundstation.mocct.plan import Action

    out = list(step)
    for pair in docked:
        both = set(pair)
        delivered = any(a.op.lower() == "transfer" and set(a.robots) == both for a in (before or ()))
        moves_on = [a for a in out if set(a.robots) == both and a.op.lower() in ("transit", "transfer")]
        if not delivered or not moves_on or any(a.op.lower() in ("split", "dock") and both & set(a.robots)
                                                for a in out):
            continue
        transit = next((a for a in moves_on if a.op.lower() == "transit"), None)
        site = transit.to_site if transit is not None else moves_on[0].from_site
        where = list(transit.path[-1:]) if transit is not None else list(moves_on[0].path[:1])
        rest = [a for a in out if a is not transit]
        split = Action(tuple(pair), "split", "here", "here", (), [(0.0, 0.0)], 0.0)
        dock = Action(tuple(pair), "dock", site, site, (), where, 0.0)
        k = rest.index(next(a for a in rest if set(a.robots) == both))
        out = [split, *rest[:k], dock, *rest[k:]]
    return out


def replan_from(sc: Scenario, poses: Mapping[str, Pose], plan: Any) -> Any:
    """A new MOCCT plan from the tracked world: objects and cars where they are now.

    An object already inside a goal's circle keeps its place only as a start position near that goal
    (the MOCCT model has no 'already delivered' state), so the formula may ask for it to be moved
    again; the search then sees it at the goal and a transfer of it costs almost nothing.
    """
    from groundstation.mocct import plan_multi

    objs = tuple(replace(o, pose=(poses[o.id][0], poses[o.id][1], poses[o.id][2])) if o.id in poses else o
                 for o in sc.objects)
    robots = tuple(replace(r, pose=(poses[r.id][0], poses[r.id][1], poses[r.id][2])) if r.id in poses else r
                   for r in sc.robots)
    return plan_multi(replace(sc, objects=objs, robots=robots), algo=getattr(plan, "algo", "basic"))


class MultiObjectExecutive(RunExecutive):
    def __init__(self, scenario: Scenario, fleet: Fleet, plan: Any, sysids: Mapping[str, int], *,
                 replan: Callable[[Mapping[str, Pose]], Any] | None = None, ids: ScriptIds | None = None,
                 limits: FS.CarLimits | None = None, geo: R.TowGeometry | None = None,
                 config: MultiConfig | None = None, event: EventSink | None = None) -> None:
        self.sc = scenario
        self.fleet = fleet
        self.plan = plan
        self.sysids = dict(sysids)
        self.replan = replan if replan is not None else (lambda poses: replan_from(scenario, poses, plan))
        self.ids = ids or ScriptIds(1)
        self.lim = limits or FS.CarLimits()
        self.geo = geo or R.TowGeometry(wind_radius=self.cfg_wind(config))
        self.cfg = config or MultiConfig()
        self.event = event or (lambda *a, **k: None)
        self.cars = [r.id for r in scenario.robots]
        self.tags = {o.id: o.tag.id for o in scenario.objects if o.tag}
        self.out = Outcome()
        self.state = "arming"
        self.k = 0
        self.jobs: list[Job] = []
        self.docked_ops: list[str] = []
        params = {"STEER_MAX": self.cfg.steer_lock} if self.cfg.steer_lock is not None else {}
        self._arming = Arming({c: fleet.links[c].session for c in self.cars}, self.cfg.arm_timeout, params=params,
                              force=self.cfg.clear_estop)
        self._deadline = math.inf
        self._waves: list[list[Any]] = []
        self._poses: dict[str, Pose] = {}
        self._idle_since = 0.0
        self._faults_before: dict[str, int] = {}
        self._link_lost_seen: set[str] = set()
        self._resync: dict[str, Resync] = {}
        self._resync_t0 = 0.0
        self._after_split: list[Any] = []     # the rest of a splitting step, compiled once the split is done
        self._hall: dict[str, int] = {}
        self.recoveries = 0
        self._fence_done: dict[str, int] = {}    # car -> faults already handled as a breach
        self._fence_tried: set[str] = set()      # cars already brought back inside once
        self._fence_handled: list[Job] = []      # failed jobs already judged for a breach
        self._pose_wait: float | None = None     # since when a step waits for fresh poses
        self.compile_in_thread = self.cfg.compile_in_thread
        self._compiling: tuple[threading.Thread, list[Any], Callable[[float, Any], None]] | None = None
        self._replanned = False                  # the plan was just re-made (in a thread): plan its first step

    @staticmethod
    def cfg_wind(config: MultiConfig | None) -> float:
        return (config or MultiConfig()).wind_radius

    def update(self, now: float, poses: Mapping[str, Pose], stopped: Mapping[str, bool]) -> Outcome:
        if self.out.done:
            return self.out
        if poses:
            self._poses = dict(poses)
        self._log_hall(now)
        if self.state == "arming":
            self._arm(now)
        elif self.state == "running":
            self._link_lost_seen |= {c for c in self.cars if self.fleet.links[c].session.lost}
            self._watch(now)
        elif self.state == "resync":
            self._do_resync(now)
        elif self.state == "idle":
            self._next(now, poses, stopped)
        elif self.state in ("compiling", "replanning"):
            self._compiled(now)
        return self.out

    def _replan_done(self, now: float, new: Any) -> None:
        if isinstance(new, Exception):
            self.event(now, "replan_failed", step=self.k, error=str(new))
        else:
            self.event(now, "replan", step=self.k, steps=len(new.steps))
            self.plan, self.k = new, 0
        if self.state == "replanning":          # from the thread: the next cycle plans the step
            self.state, self._replanned = "idle", True

    def _compile(self, now: float, work: Callable[[], list[list[Any]]]) -> bool:
        """`self._waves = work()`, then the wave is dispatched (`_offload`); True when it went to the thread."""
        def then(now: float, waves: list[list[Any]]) -> None:
            self._waves = waves
            if self.state == "compiling":
                self._dispatch_wave(now)
                self.state = "running"

        return self._offload(now, "compiling", work, then)

    def _offload(self, now: float, state: str, work: Callable[[], Any], then: Callable[[float, Any], None]) -> bool:
        """`then(now, work())`: here, or (`compile_in_thread`, the lab's wall clock) in a thread while the
        loop goes on tracking, feeding poses and serving the links, in state `state`; True when it went
        to the thread (the caller returns; `then` runs in the loop's thread when the work is done).

        Why: a step's compile held the lab loop 1-1.5 s alone and 7-13 s on a loaded machine, a re-plan
        5-8 s; meanwhile no pose reached the cars and the guards saw tracking as lost (issue 30). The
        lockstep HIL computes inline: its simulated time does not pass meanwhile (deterministic)."""
        if not self.compile_in_thread:
            then(now, work())
            return False
        box: list[Any] = []

        def run() -> None:
            try:
                box.append(("ok", work()))
            except BaseException as exc:  # noqa: BLE001 - handed to the loop's thread, raised there
                box.append(("error", exc))

        t = threading.Thread(target=run, name=f"tailbot-{state}", daemon=True)
        self._compiling = (t, box, then)
        self.state = state
        self.event(now, state, step=self.k)
        t.start()
        return True

    def _compiled(self, now: float) -> None:
        assert self._compiling is not None
        t, box, then = self._compiling
        if t.is_alive() or not box:
            return
        self._compiling = None
        kind, value = box[0]
        if kind == "error":
            raise value
        then(now, value)

    def _arm(self, now: float) -> None:
        armed = self._arming.update(now)
        if armed:
            self.event(now, "armed", cars=self.cars)
            self.state, self._idle_since = "idle", now
        elif armed is False:
            self.finish(now, False, self._arming.error or "could not arm every car")

    def _next(self, now: float, poses: Mapping[str, Pose], stopped: Mapping[str, bool]) -> None:
        stale = [c for c in self.cars if c not in poses]
        if stale:                           # the step is compiled from every car's fresh pose: wait, with a deadline
            if self._pose_wait is None:
                self._pose_wait = now
                self.event(now, "wait", what="fresh pose", cars=", ".join(stale), within_s=self.cfg.pose_wait)
            elif now - self._pose_wait > self.cfg.pose_wait:
                self.finish(now, False, f"no fresh pose of {', '.join(stale)} within {self.cfg.pose_wait:g} s "
                                        "before a step: the tracker falls behind the camera (an overloaded machine?)")
            return
        self._pose_wait = None
        moving = [o.id for o in self.sc.objects if o.id in poses and not stopped.get(o.id, False)]
        if moving and now - self._idle_since < self.cfg.settle_timeout:
            return
        if self.k > 0 and formula_holds(self.sc, poses):
            # the goal formula holds after a step (the plan's steps ended, a step ended differently from
            # the plan, or a re-plan from the tracked world, which moves delivered objects again as it
            # knows no delivered state, got there early): going on could only undo it
            self.finish(now, True, "goal formula satisfied")
            return
        replanned, self._replanned = self._replanned, False
        done = self.k >= len(self.plan.steps)
        # a re-plan when the world left the plan's bundles, and also when the plan is used up without the
        # formula (soak run 14: o2 ended 0.31 m from its goal, inside the old 0.35 m divergence tolerance
        # but outside the goal's 0.30 m circle, and the run ended "formula does not hold" with re-plans left)
        if (self.k > 0 and not replanned and (done or self._diverged(poses)) and self.replan is not None
                and self.out.replans < self.cfg.max_replans):
            self.out.replans += 1
            world = dict(poses)

            def replan() -> Any:
                try:
                    return self.replan(world)
                except Exception as exc:  # noqa: BLE001 - an unplannable world: go on with the old plan
                    return exc

            if self._offload(now, "replanning", replan, self._replan_done):
                return
        if self.k >= len(self.plan.steps):
            ok = formula_holds(self.sc, poses)
            self.finish(now, ok, "goal formula satisfied" if ok else "plan finished but the formula does not hold")
            return
        step = self.plan.steps[self.k]
        if self.k > 0:
            step = redock_after_delivery(step, self.plan.steps[self.k - 1], self._docked_pairs())
        step, there = already_delivered(self.sc, step, poses)
        if there:
            self.event(now, "already_delivered", step=self.k + 1,
                       transfers=[{"robots": list(a.robots), "objects": list(a.objects), "to": a.to_site} for a in there])
        self.k += 1
        cur = {c: poses[c] for c in self.cars}
        self.jobs = []
        self._faults_before = {c: len(self.fleet.links[c].session.faults) for c in self.cars}
        self._link_lost_seen = {c for c in self.cars if self.fleet.links[c].session.lost}
        ctx = self._ctx(poses)
        # a step redone after an interruption may repeat a split that already happened
        step = [a for a in step if not (a.op.lower() == "split" and self._undocked(a.robots))]
        for a in step:
            if a.op == "dock":
                self.fleet.assign(a.robots[0], partner=a.robots[1])
                self.fleet.assign(a.robots[1], partner=a.robots[0])
            self.event(now, "dispatch", step=self.k, op=a.op, robots=list(a.robots), objects=list(a.objects),
                       from_site=a.from_site, to_site=a.to_site)
        extra = missing_splits(step, self._docked_pairs())
        if extra:                   # e.g. a re-plan from the tracked world, which knows no docked pairs
            self.event(now, "split_inserted", step=self.k, pairs=[list(a.robots) for a in extra])
            step = extra + list(step)
        splits = split_groups(step, cur, ctx, self.ids, self.lim, self.geo, label=f"s{self.k}")
        held = [] if splits else [c for c in self.cars if self._hall.get(c) == 1]     # still hooked: a failed tow
        jam = [] if splits else [c for c in R.jammed(cur, self._docked_pairs()) if c not in held]
        if held or jam:             # let go / back off first, then the step from where the cars then stand
            self.event(now, "unjam", step=self.k, cars=jam, release=held)
            splits = [CompiledAction("release", {c: R.release(cur[c], self.ids(), self.lim, self.geo)}, None)
                      for c in held]
            splits += [CompiledAction("unjam", {c: R.back_off(cur[c], self.ids(), self.lim, self.geo)}, None)
                       for c in jam]
        if splits:
            self._after_split = [a for a in step if a.op.lower() != "split"]
            self._waves = [splits]
        else:
            self._after_split = []
            if self._compile(now, lambda: self._compile_waves(list(step), cur, ctx)):
                return
        self._dispatch_wave(now)
        self.state = "running"

    def _compile_waves(self, acts: list[Any], cur: Mapping[str, Pose], ctx: StepContext) -> list[list[Any]]:
        out = compile_step(acts, cur, self.sysids, self.ids, ctx, self.lim, self.geo, self.tags, label=f"s{self.k}")
        return [[ca for ca in out if ca.wave == w] for w in sorted({ca.wave for ca in out})]

    def _docked_pairs(self) -> list[tuple[str, str]]:
        """Pairs whose cars both report hall = docked and were docked to each other (last DOCK)."""
        out: list[tuple[str, str]] = []
        for car in self.cars:
            partner = self.fleet.assignments[car].partner
            if (partner in self.fleet.assignments and car < partner and self.fleet.assignments[partner].partner == car
                    and self._hall.get(car) == 2 and self._hall.get(partner) == 2):
                out.append((car, partner))
        return out

    def _undocked(self, robots: Sequence[str]) -> bool:
        """True when every car's hall sensor has been heard and at least one reads not docked."""
        halls = [self._hall.get(r) for r in robots]
        return all(h is not None for h in halls) and any(h != 2 for h in halls)

    def _log_hall(self, now: float) -> None:
        """A `hall` event whenever a car's reported hall sensor (TAILBOT_DOCK_STATUS) changes."""
        for car in self.cars:
            dock = self.fleet.links[car].session.dock
            if dock is None:
                continue
            h = int(dock.get("hall", 0))
            if self._hall.get(car) != h:
                self._hall[car] = h
                self.event(now, "hall", car=car, hall=h, state=HALL_NAMES.get(h, str(h)))

    def _dispatch_wave(self, now: float) -> None:
        """Dispatch the step's next wave (actions of one car queue in order; groups start together)."""
        if not self._waves:                 # nothing left to run (e.g. a split-only step already split)
            self._deadline = now
            return
        wave = self._waves.pop(0)
        if any(ca.source is not None for ca in wave):
            ctx = self._ctx(self._poses)
            cur = {c: self._poses[c] for c in self.cars if c in self._poses}
            wave = [compile_step([ca.source], cur, self.sysids, self.ids, ctx, self.lim, self.geo, self.tags,
                                 label=f"s{self.k}")[0] if ca.source is not None else ca for ca in wave]
        for ca in wave:
            if ca.group is not None:
                self.jobs += self.fleet.dispatcher.dispatch_group({c: comp.script for c, comp in ca.scripts.items()},
                                                                  ca.group, label=ca.op)
            else:
                for c, comp in ca.scripts.items():
                    self.jobs.append(self.fleet.dispatcher.dispatch(c, comp.script, label=ca.op))
            self.out.primitives_executed += 1
            self.out.primitives.append(ca.op)
        per_car: dict[str, float] = {}
        for ca in wave:
            for c, comp in ca.scripts.items():
                per_car[c] = per_car.get(c, 0.0) + sum(s.timeout for s in comp.script.segments)
        self._deadline = now + max(per_car.values(), default=0.0) + self.cfg.step_slack

    def _diverged(self, poses: Mapping[str, Pose]) -> bool:
        """True when the tracked arrangement after step k differs from the plan's bundles."""
        bundles = getattr(self.plan, "bundles", None)
        if not bundles or self.k >= len(bundles):
            return False
        expect = bundles[self.k]
        sites = self.plan.sites
        goal_radius = {g.id: g.radius for g in self.sc.goals}
        for site, objs in expect.items():
            pos = sites.get(site)
            if pos is None:
                continue
            # an object the plan has in a goal must be inside that goal's arrival circle, the formula's own
            # test (arrangement); elsewhere (a start site) within DIVERGED_M of where the plan has it
            tol = goal_radius.get(site, DIVERGED_M)
            for o in objs:
                p = poses.get(o)
                if p is not None and math.hypot(p[0] - pos[0], p[1] - pos[1]) > tol:
                    return True
        return False

    def _ctx(self, poses: Mapping[str, Pose]) -> StepContext:
        return StepContext({o.id: (poses[o.id][0], poses[o.id][1]) for o in self.sc.objects if o.id in poses},
                           (self.sc.arena.size[0] / 2, self.sc.arena.size[1] / 2),
                           {r.id: r.tail.length for r in self.sc.robots},
                           obstacles=tuple(ob.polygon for ob in self.sc.arena.obstacles),
                           fence=F.fences(self.fleet.links[c].session for c in self.cars),
                           goal_radius={g.id: g.radius for g in self.sc.goals})

    def _fence(self, now: float) -> bool:
        """A script failed on a geofence breach: bring that car back inside at once (one try per car, not
        while docked), the step then counts as failed; a second breach or a failed recovery stops the
        run with the breach as the reason. True when the run was stopped."""
        for j in list(self.jobs):
            if j.state != "failed" or any(j is h for h in self._fence_handled):
                continue
            session = self.fleet.links[j.car].session
            seen = max(self._faults_before.get(j.car, 0), self._fence_done.get(j.car, 0))
            f = F.breach(session, seen)
            if j.label != "fence_recovery" and f is None:
                continue
            self._fence_handled.append(j)
            self._fence_done[j.car] = len(session.faults)
            pose = self._poses.get(j.car)
            if (j.label == "fence_recovery" and f is None and pose is not None
                    and F.outside_by(pose, F.fence_of(session)) < -0.05):
                # back inside, though its script did not end as compiled (measured: a segment timed out
                # after the arc had brought the car 0.3 m inside)
                self.event(now, "fence_recovered", car=j.car, pose=[round(v, 3) for v in pose], reason=j.reason)
                continue
            where = f" at ({pose[0]:.2f}, {pose[1]:.2f})" if pose is not None else ""
            why = ("bringing it back inside failed" if j.label == "fence_recovery" or j.car in self._fence_tried
                   else "it is docked to its partner" if self._hall.get(j.car) == 2
                   else "it is not tracked" if pose is None else "")
            if why:
                self.event(now, "fence_stop", car=j.car, reason=why)
                self.finish(now, False, f"{j.car} breached the geofence{where} and {why}: run stopped "
                                        "(drive it inside by hand, then run again)")
                return True
            assert pose is not None
            self._fence_tried.add(j.car)
            comp = F.back_inside(pose, F.fence_of(session), self.ids(), self.lim)
            self.jobs.append(self.fleet.dispatcher.dispatch(j.car, comp.script, label="fence_recovery"))
            self._deadline = max(self._deadline, now + sum(s.timeout for s in comp.script.segments)
                                 + self.cfg.step_slack)
            self.event(now, "fence_recovery", car=j.car, pose=[round(v, 3) for v in pose],
                       outside_m=round(F.outside_by(pose, F.fence_of(session)), 3),
                       script_id=comp.script.script_id)
        return False

    def _watch(self, now: float) -> None:
        if self._fence(now):
            return
        open_jobs = [j for j in self.jobs if j.state not in ("finished", "failed", "stopped")]
        if any(j.state == "failed" for j in self.jobs):
            # the rest of the step was planned for a world where that job succeeded: drop what has not
            # started yet and re-plan from the tracked world once the running jobs are done
            for j in open_jobs:
                if j.start is None and j.label != "fence_recovery":
                    j.state, j.reason, j.finished_at = "stopped", "an earlier job of the step failed", now
            open_jobs = [j for j in open_jobs if j.state != "stopped"]
        if open_jobs and now > self._deadline:
            for j in open_jobs:               # e.g. a group whose partner failed before it started
                if j.start is not None:
                    self.fleet.links[j.car].session.abort(now, j.script.script_id)
                j.state, j.reason, j.finished_at = "failed", "step deadline passed", now
            self.event(now, "step_deadline", step=self.k, jobs=[j.label for j in open_jobs])
            open_jobs = []
        if open_jobs:
            return
        failed = [j for j in self.jobs if j.state != "finished"]
        if not failed and not self._waves and self._after_split:
            # the pair has parted: the rest of the step from the cars' tracked poses
            rest, self._after_split = self._after_split, []
            cur = {c: self._poses[c] for c in self.cars if c in self._poses}
            self.event(now, "split_done", step=self.k, poses={c: [round(v, 3) for v in p] for c, p in cur.items()})
            ctx = self._ctx(self._poses)
            self._waves = []
            if rest and self._compile(now, lambda: self._compile_waves(rest, cur, ctx)):
                return
        if not failed and self._waves:
            self._dispatch_wave(now)
            return
        self._after_split = []
        hit = {j.car: why for j in failed
               if (why := interruption(j, self.fleet.links[j.car].session, self._faults_before.get(j.car, 0),
                                       j.car in self._link_lost_seen)) is not None}
        if hit and self.recoveries < self.cfg.max_recoveries:
            self.recoveries += 1
            self.out.history.append({"step": self.k, "jobs": len(self.jobs), "failed": len(failed),
                                     "interrupted": hit})
            self.event(now, "step_interrupted", step=self.k, cars=hit, recoveries=self.recoveries)
            self.k -= 1                          # redo this step from the tracked state once the cars are back
            self._resync = {c: Resync(self.fleet.links[c].session, now) for c in hit}
            self.state, self._resync_t0 = "resync", now
            return
        self.out.history.append({"step": self.k, "jobs": len(self.jobs), "failed": len(failed)})
        if failed:
            self.out.failures += len(failed)
            self.event(now, "step_failed", step=self.k, failed=[getattr(j, "label", "") for j in failed])
        self.event(now, "step_done", step=self.k)
        self.state, self._idle_since = "idle", now

    def _do_resync(self, now: float) -> None:
        pending = [c for c, r in self._resync.items() if not r.update(now)]
        if not pending:
            self.event(now, "resynced", cars=sorted(self._resync), after_s=round(now - self._resync_t0, 3))
            self._resync = {}
            self.state, self._idle_since = "idle", now
        elif now - self._resync_t0 > self.cfg.resync_timeout:
            self.finish(now, False, f"{', '.join(pending)} not back within {self.cfg.resync_timeout:.0f} s")

    def progress_line(self, known: Mapping[str, Pose], ages: Mapping[str, float] | None = None) -> str:
        """Objects at goals counted on the last tracked pose of each object (not this cycle's frame)."""
        n = len(self.plan.steps)
        placed = sum(1 for v in arrangement(self.sc, known).values() if v != START)
        unseen = [o.id for o in self.sc.objects if o.id not in known]
        tail = f"; not tracked yet: {', '.join(unseen)}" if unseen else ""
        return f"step {self.k} of {n} ({self.state}), {placed} of {len(self.sc.objects)} objects at goals{tail}"

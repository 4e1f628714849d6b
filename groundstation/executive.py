"""Mission executives: turn a plan into dispatched motion scripts and watch them, one `update()` a cycle.

Why here and not in fleet/: the executive joins planning, MOCCT, tracking and the fleet; it is the
same code for `tailbot sim` (simulated clock, HIL) and `tailbot run` (wall clock, real cars). It
never blocks: the caller's loop advances time, feeds tracked poses and calls `update(now, ...)`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from groundstation.fleet import fence as F
from groundstation.fleet import scripts as FS
from groundstation.fleet.arming import Arming
from groundstation.fleet.dispatch import Job, ScriptIds
from groundstation.fleet.loop import Fleet
from groundstation.geometry import Pose
from groundstation.planning import validity as V
from groundstation.scenario import Scenario
from protocol import messages as M

EventSink = Callable[..., None]


@dataclass(frozen=True)
class ExecConfig:
    """Limits of one run; the defaults suit the dissertation's single-object task."""

    max_primitives: int = 40          # give up after this many dispatched primitives
    max_failures: int = 4             # consecutive failed scripts before giving up
    settle_timeout: float = 4.0       # wait this long for the object to come to rest before planning
    arm_timeout: float = 10.0
    clear_estop: bool = False         # force-arm: clears a latched emergency stop (an operator's decision)
    max_recoveries: int = 12          # primitives cut off by link loss / reboot / tracking loss, retried
    resync_timeout: float = 60.0      # give up when a car is not back and re-armed within this long


@dataclass
class Outcome:
    """What happened, for the summary JSON and the final table."""

    done: bool = False
    success: bool = False
    reason: str = ""
    primitives_executed: int = 0
    failures: int = 0
    replans: int = 0
    ineffective: int = 0      # primitives that moved the object less than their model allows (not re-sent as they were)
    history: list[dict[str, Any]] = field(default_factory=list)
    primitives: list[str] = field(default_factory=list)   # names of the primitives run, in order


def _dist(a: Pose | tuple[float, float], b: tuple[float, float]) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def u_minus_clearance(sc: Scenario, obj_pose: Pose, motion: Any) -> V.Clearance:
    """u- keeps inside the arena and clear of the object (the tail would push it before u)."""
    geo = getattr(motion, "geometry", {}) or {}
    r = float(geo.get("clearance", 0.25))
    half = (sc.arena.size[0] / 2, sc.arena.size[1] / 2)
    return V.Clearance(half, margin=0.2, avoid=((obj_pose[0], obj_pose[1], r),),
                       obstacles=tuple(ob.polygon for ob in sc.arena.obstacles),
                       final_turn=int(geo.get("final_turn", 0)))


def compile_motion(sc: Scenario, motion: Any, car_pose: Pose, obj_pose: Pose, script_id: int,
                   lim: FS.CarLimits, target_tag: int = -1) -> FS.Compiled:
    """A primitive's robot motion as the script the car runs: Dubins u- from the tracked car pose with
    the clearance above, then the primitive's segments (one definition for the executive and calibration)."""
    return FS.compile_robot_motion(motion, car_pose, script_id, lim, target=target_tag,
                                  clear=u_minus_clearance(sc, obj_pose, motion))


RECOVERABLE_FAULTS = (M.TAILBOT_FAULT_LINK_LOST, M.TAILBOT_FAULT_REBOOT, M.TAILBOT_FAULT_POSE_LOST)


def interruption(job: Job, session: Any, faults_before: int, link_lost_seen: bool) -> str | None:
    """Why a failed job was cut off by the environment (link loss, reboot, tracking loss), else None.

    Such a primitive is retried from the current tracked state after the car is re-synchronised,
    instead of counting as a failure of the plan.
    """
    if job.state == "finished":
        return None
    if link_lost_seen:
        return "link lost"
    names = {M.TAILBOT_FAULT_LINK_LOST: "link lost (car failsafe)", M.TAILBOT_FAULT_REBOOT: "car rebooted",
             M.TAILBOT_FAULT_POSE_LOST: "pose feedback lost"}
    for f in session.faults[faults_before:]:
        if f["code"] in RECOVERABLE_FAULTS:
            return names[f["code"]]
    # the car's TAILBOT_FAULT may have been sent while the link was out (lost), but its script's final
    # status, repeated at 1 Hz, carries the same code as its reason (measured: one car's radio out 3 s
    # mid-tow, the fault frame lost, "script failed at segment 2 (reason 3)" counted as a plan failure)
    p = getattr(session, "progress", None)
    if p is not None and p.script_id == job.script.script_id and p.reason in RECOVERABLE_FAULTS:
        return names[p.reason]
    reason = job.reason or ""
    if reason.startswith("tracking_lost"):
        return "tracking lost"
    hb = session.health.heartbeat
    if hb is not None and not hb.armed:
        return "car disarmed (rebooted?)"
    if hb is not None and hb.custom_mode == M.TAILBOT_MODE_FAILSAFE:
        return "car in link failsafe"
    if "no COMMAND_ACK" in reason or "upload failed" in reason:
        return "link too lossy for the request"
    if reason.startswith("start failed: car answered"):
        return "start refused by the car (it did not run)"
    return None


class Resync:
    """Bring a car back after an interruption: wait for its link, re-read its parameters, re-arm.

    Why: after an outage or a reboot the ground station's view of the car (params, armed state,
    loaded script) may be stale; nothing is dispatched until the car is known again.
    """

    def __init__(self, session: Any, now: float) -> None:
        self.session = session
        self.t0 = now
        self.params_op: Any = None
        self.arm_op: Any = None
        self.step = "link"

    def update(self, now: float) -> bool:
        """True once the car is connected, its parameters re-read and it is armed."""
        s = self.session
        if s.lost or s.health.heartbeat is None:
            self.step = "link"
            return False
        if self.step == "link":
            self.step, self.params_op = "params", s.fetch_params(now)
        if self.step == "params":
            if not self.params_op.done:
                return False
            self.step = "arm"                    # a failed fetch is not fatal: the car's values stand
        if self.step == "arm":
            # always (re-)arm: the last heartbeat may predate a reboot, and arming is idempotent
            if self.arm_op is None or (self.arm_op.done and not self.arm_op.ok):
                self.arm_op = s.arm(now)
            elif self.arm_op.ok:
                self.step = "done"
        return self.step == "done"


class RunExecutive:
    """What the single- and multi-object executives share of `groundstation.runtime.Executive`: the
    outcome, `done`, `finish` and the public `stop` the runtime calls after it stopped every car."""

    out: Outcome
    state: str
    event: EventSink

    @property
    def done(self) -> bool:
        return self.out.done

    def finish(self, now: float, success: bool, reason: str) -> None:
        if self.out.done:
            return
        self.out.done, self.out.success, self.out.reason = True, success, reason
        self.state = "done"
        self.event(now, "finished", success=success, reason=reason)

    def stop(self, now: float, reason: str) -> None:
        """End the run unsuccessfully (the runtime has already stopped every car)."""
        self.finish(now, False, reason)


class SingleObjectExecutive(RunExecutive):
    """Single-object task: the planner's next primitive from the tracked state, dispatched to the car.

    simple / adjustable / adjustable+replanning are the planner's variants (`Planner.next_step`
    re-aims φ and replans from the observed object); the executive supplies the observations at
    each primitive start, once the object has come to rest.
    """

    def __init__(self, scenario: Scenario, fleet: Fleet, planner: Any, *, ids: ScriptIds | None = None,
                 limits: FS.CarLimits | None = None, config: ExecConfig | None = None,
                 event: EventSink | None = None) -> None:
        self.sc = scenario
        self.fleet = fleet
        self.planner = planner
        self.ids = ids or ScriptIds(1)
        self.lim = limits or FS.CarLimits()
        self.cfg = config or ExecConfig()
        self.event = event or (lambda *a, **k: None)
        self.car = scenario.robots[0].id
        self.obj = scenario.object(scenario.task.object)
        self.goal = scenario.goal(scenario.task.goal)
        self.target_tag = self.obj.tag.id if self.obj.tag else -1
        self.out = Outcome()
        self.state = "arming"
        self._arming = Arming({self.car: fleet.links[self.car].session}, self.cfg.arm_timeout,
                              force=self.cfg.clear_estop)
        self._job: Job | None = None
        self._idle_since: float | None = None
        self._current: Any = None
        self._to_judge: Any = None               # the last primitive that ran, not yet compared with its model
        self._faults_before = 0
        self._link_lost_seen = False
        self._resync: Resync | None = None
        self.recoveries = 0
        fleet.assign(self.car, target=self.obj.id)

    # ---------------------------------------------------------------------------------------------
    def at_goal(self, obj_pose: Pose) -> bool:
        return _dist(obj_pose, self.goal.position) <= self.goal.radius

    def update(self, now: float, poses: Mapping[str, Pose], stopped: Mapping[str, bool]) -> Outcome:
        if self.out.done:
            return self.out
        session = self.fleet.links[self.car].session
        if self.state == "arming":
            armed = self._arming.update(now)
            if armed:
                self.event(now, "armed", car=self.car)
                self.state, self._idle_since = "idle", now
            elif armed is False:
                self.finish(now, False, self._arming.error or f"could not arm {self.car}")
            return self.out
        if self.state == "running":
            self._link_lost_seen = self._link_lost_seen or session.lost
            self._watch(now)
            return self.out
        if self.state == "resync":
            assert self._resync is not None
            if self._resync.update(now):
                self.event(now, "resynced", car=self.car, after_s=round(now - self._resync.t0, 3))
                self.state, self._idle_since, self._resync = "idle", now, None
            elif now - self._resync.t0 > self.cfg.resync_timeout:
                self.finish(now, False, f"{self.car} not back within {self.cfg.resync_timeout:.0f} s "
                                         f"(stuck at: {self._resync.step})")
            return self.out
        # idle: plan the next primitive once the car and object are tracked and the object is at rest
        if self.car not in poses or self.obj.id not in poses:
            return self.out
        obj_pose, car_pose = poses[self.obj.id], poses[self.car]
        rested = bool(stopped.get(self.obj.id, False))
        if not rested and now - (self._idle_since or now) < self.cfg.settle_timeout:
            return self.out
        if self.at_goal(obj_pose):
            self.finish(now, True, f"object within {self.goal.radius:.2f} m of {self.goal.id}")
            return self.out
        if self.out.primitives_executed >= self.cfg.max_primitives:
            self.finish(now, False, f"{self.cfg.max_primitives} primitives executed without reaching the goal")
            return self.out
        self._judge_last(now, obj_pose)
        replans_before = getattr(self.planner, "replans", 0)
        step = self.planner.next_step(obj_pose, car_pose)
        self.out.replans += getattr(self.planner, "replans", 0) - replans_before
        if step is None:
            self.finish(now, False, "the plan is exhausted and the object is not at the goal")
            return self.out
        sid = self.ids()
        compiled = compile_motion(self.sc, step.motion, car_pose, obj_pose, sid, self.lim, self.target_tag)
        self._job = self.fleet.dispatcher.dispatch(self.car, compiled.script, label=step.name)
        self._current = step
        self._faults_before, self._link_lost_seen = len(session.faults), session.lost
        self.state = "running"
        k = self.out.primitives_executed + 1
        self.event(now, "dispatch", car=self.car, script_id=sid, primitive=step.name, k=k, phi=step.phi,
                   object_before=list(obj_pose), predicted=list(step.object_after),
                   segments=len(compiled.script.segments))
        return self.out

    def _judge_last(self, now: float, obj_pose: Pose) -> None:
        """The last primitive against its model, once the object is at rest: one that moved it less than the
        model allows (`Planner.judge`: short by more than 2 σ of the primitive along the predicted
        displacement) is logged as `primitive_ineffective` and is not sent again unchanged from here (the
        planner replans from the observed state without it: another φ, the other sense or primitive)."""
        step, self._to_judge = self._to_judge, None
        judge = getattr(self.planner, "judge", None)
        if step is None or judge is None:
            return
        verdict = judge(step, obj_pose)
        if verdict is not None:
            self.out.ineffective += 1
            self.event(now, "primitive_ineffective", car=self.car, primitive=step.name, phi=step.phi,
                       rotation=step.rotation, object_before=list(step.object_before), object_now=list(obj_pose),
                       **{k: round(v, 4) if isinstance(v, float) else v for k, v in verdict.items()})

    def _clearance(self, obj_pose: Pose, motion: Any) -> V.Clearance:
        return u_minus_clearance(self.sc, obj_pose, motion)

    def _watch(self, now: float) -> None:
        job = self._job
        if job is None or job.state not in ("finished", "failed", "stopped"):
            return
        step = self._current
        rec = {"primitive": step.name, "phi": step.phi, "script_id": job.script.script_id, "state": job.state,
               "predicted": list(step.object_after), "object_before": list(step.object_before),
               "reason": getattr(job, "reason", "")}
        self.out.history.append(rec)
        self.out.primitives.append(step.name)
        self.out.primitives_executed += 1
        session = self.fleet.links[self.car].session
        if job.state == "failed" and F.breach(session, self._faults_before) is not None:
            # the car is outside its fence: a next primitive from there would fail at once (never retried blind)
            self.event(now, "fence_stop", car=self.car, reason="a breach stops a single-object run")
            self.finish(now, False, f"{self.car} breached the geofence: run stopped (drive it inside by hand, "
                                    "then run again)")
            return
        why = interruption(job, session, self._faults_before, self._link_lost_seen)
        if why is not None and self.recoveries < self.cfg.max_recoveries:
            self.recoveries += 1
            rec["interrupted"] = why
            self.event(now, "primitive_interrupted", car=self.car, why=why, recoveries=self.recoveries, **rec)
            self.planner.retry_step()           # the same primitive again, re-based on the tracked state
            self._job = None
            self.state, self._resync = "resync", Resync(session, now)
            return
        self._to_judge = step                    # against its model once the object is at rest (_judge_last)
        if job.state == "finished":
            self.out.failures = 0
        else:
            self.out.failures += 1
            self.event(now, "primitive_failed", car=self.car, **rec)
            if self.out.failures >= self.cfg.max_failures:
                self.finish(now, False, f"{self.out.failures} primitives in a row failed (last: {rec['reason']})")
                return
        self.event(now, "primitive_done", car=self.car, **rec)
        self._job = None
        self.state, self._idle_since = "idle", now

    def progress_line(self, known: Mapping[str, Pose], ages: Mapping[str, float] | None = None) -> str:
        """`known`: the last tracked pose of each entity; `ages`: how old each is (s)."""
        if self.obj.id in known:
            age = (ages or {}).get(self.obj.id)
            seen = f" (seen {age:.1f} s ago)" if age is not None else ""
            where = f"{_dist(known[self.obj.id], self.goal.position):.2f} m from {self.goal.id}{seen}"
        else:
            where = "not tracked yet"
        return f"primitive {self.out.primitives_executed} ({self.state}), {self.obj.id} {where}"

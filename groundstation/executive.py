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

from groundstation.fleet import compile as C
from groundstation.fleet.dispatch import Job, ScriptIds
from groundstation.fleet.loop import Fleet
from groundstation.scenario import Scenario

Pose = tuple[float, float, float]
EventSink = Callable[..., None]


@dataclass(frozen=True)
class ExecConfig:
    """Limits of one run; the defaults suit the dissertation's single-object task."""

    max_primitives: int = 40          # give up after this many dispatched primitives
    max_failures: int = 4             # consecutive failed scripts before giving up
    settle_timeout: float = 4.0       # wait this long for the object to come to rest before planning
    arm_timeout: float = 10.0


@dataclass
class Outcome:
    """What happened, for the summary JSON and the final table."""

    done: bool = False
    success: bool = False
    reason: str = ""
    primitives_executed: int = 0
    failures: int = 0
    replans: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)


def _dist(a: Pose | tuple[float, float], b: tuple[float, float]) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


class SingleObjectExecutive:
    """Single-object task: the planner's next primitive from the tracked state, dispatched to the car.

    simple / adjustable / adjustable+replanning are the planner's variants (`Planner.next_step`
    re-aims φ and replans from the observed object); the executive supplies the observations at
    each primitive start, once the object has come to rest.
    """

    def __init__(self, scenario: Scenario, fleet: Fleet, planner: Any, *, ids: ScriptIds | None = None,
                 limits: C.CarLimits | None = None, config: ExecConfig | None = None,
                 event: EventSink | None = None) -> None:
        self.sc = scenario
        self.fleet = fleet
        self.planner = planner
        self.ids = ids or ScriptIds(1)
        self.lim = limits or C.CarLimits()
        self.cfg = config or ExecConfig()
        self.event = event or (lambda *a, **k: None)
        self.car = scenario.robots[0].id
        self.obj = scenario.object(scenario.task.object)
        self.goal = scenario.goal(scenario.task.goal)
        self.target_tag = self.obj.tag.id if self.obj.tag else -1
        self.out = Outcome()
        self.state = "arming"
        self._arm_op = None
        self._arm_t0: float | None = None
        self._job: Job | None = None
        self._idle_since: float | None = None
        self._current: Any = None
        fleet.assign(self.car, target=self.obj.id)

    # ---------------------------------------------------------------------------------------------
    def at_goal(self, obj_pose: Pose) -> bool:
        return _dist(obj_pose, self.goal.position) <= self.goal.radius

    def update(self, now: float, poses: Mapping[str, Pose], stopped: Mapping[str, bool]) -> Outcome:
        if self.out.done:
            return self.out
        session = self.fleet.links[self.car].session
        if self.state == "arming":
            if self._arm_op is None:
                self._arm_t0 = now
                self._arm_op = session.arm(now)
            elif self._arm_op.done:
                if self._arm_op.ok:
                    self.event(now, "armed", car=self.car)
                    self.state, self._idle_since = "idle", now
                elif now - (self._arm_t0 or now) < self.cfg.arm_timeout:
                    self._arm_op = session.arm(now)
                else:
                    self._finish(now, False, f"could not arm {self.car}: {self._arm_op.error}")
            return self.out
        if self.state == "running":
            self._watch(now)
            return self.out
        # idle: plan the next primitive once the car and object are tracked and the object is at rest
        if self.car not in poses or self.obj.id not in poses:
            return self.out
        obj_pose, car_pose = poses[self.obj.id], poses[self.car]
        rested = bool(stopped.get(self.obj.id, False))
        if not rested and now - (self._idle_since or now) < self.cfg.settle_timeout:
            return self.out
        if self.at_goal(obj_pose):
            self._finish(now, True, f"object within {self.goal.radius:.2f} m of {self.goal.id}")
            return self.out
        if self.out.primitives_executed >= self.cfg.max_primitives:
            self._finish(now, False, f"{self.cfg.max_primitives} primitives executed without reaching the goal")
            return self.out
        replans_before = getattr(self.planner, "replans", 0)
        step = self.planner.next_step(obj_pose, car_pose)
        self.out.replans += getattr(self.planner, "replans", 0) - replans_before
        if step is None:
            self._finish(now, False, "the plan is exhausted and the object is not at the goal")
            return self.out
        sid = self.ids()
        compiled = C.compile_robot_motion(step.motion, car_pose, sid, self.lim, target=self.target_tag)
        self._job = self.fleet.dispatcher.dispatch(self.car, compiled.script, label=step.name)
        self._current = step
        self.state = "running"
        k = self.out.primitives_executed + 1
        self.event(now, "dispatch", car=self.car, script_id=sid, primitive=step.name, k=k, phi=step.phi,
                   object_before=list(obj_pose), predicted=list(step.object_after),
                   segments=len(compiled.script.segments))
        return self.out

    def _watch(self, now: float) -> None:
        job = self._job
        if job is None or job.state not in ("finished", "failed", "stopped"):
            return
        step = self._current
        rec = {"primitive": step.name, "phi": step.phi, "script_id": job.script.script_id, "state": job.state,
               "predicted": list(step.object_after), "object_before": list(step.object_before),
               "reason": getattr(job, "reason", "")}
        self.out.history.append(rec)
        self.out.primitives_executed += 1
        if job.state == "finished":
            self.out.failures = 0
        else:
            self.out.failures += 1
            self.event(now, "primitive_failed", car=self.car, **rec)
            if self.out.failures >= self.cfg.max_failures:
                self._finish(now, False, f"{self.out.failures} primitives in a row failed (last: {rec['reason']})")
                return
        self.event(now, "primitive_done", car=self.car, **rec)
        self._job = None
        self.state, self._idle_since = "idle", now

    def _finish(self, now: float, success: bool, reason: str) -> None:
        self.out.done, self.out.success, self.out.reason = True, success, reason
        self.state = "done"
        self.event(now, "finished", success=success, reason=reason)

    def progress_line(self, poses: Mapping[str, Pose]) -> str:
        d = _dist(poses[self.obj.id], self.goal.position) if self.obj.id in poses else float("nan")
        return f"primitive {self.out.primitives_executed} ({self.state}), {self.obj.id} {d:.2f} m from {self.goal.id}"

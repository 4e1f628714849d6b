"""Dispatch: per car, a queue of scripts (its part of the plan); upload, start, watch, next.

Groups (the two cars of a DOCK, pair tow or SPLIT) start together: every member is uploaded first,
then all are started in the same cycle. A group is one dispatch, not a name: each `dispatch_group`
call gets its own key (the name plus an attempt number), so a step dispatched again after a failure
never waits for the jobs of its earlier attempt (issue 30: it did, and the pair deadlocked).
Every wait has a deadline from its own start (docs/interfaces.md, "Wait states of the lab path"): a
script starts only on a fresh pose of its car (else it fails as tracking lost, which the executive
recovers by re-synchronising and redoing the step), and a group member waits for its partners at
most their queued work plus a slack (else the group fails); a member that ended before it started
fails its group at once. A lost car's queue pauses (its next script is neither
uploaded nor started) until the link is back. `stop_all` sends an emergency stop to every car and
clears every queue (operator interrupt, camera loss, a fault the plan cannot absorb).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from groundstation.fleet.monitor import BAD, DONE, LINK_LOST, MonitorConfig, ScriptWatch
from groundstation.fleet.ops import Op
from groundstation.fleet.session import CarSession, Event
from protocol import script as S

QUEUED, UPLOADING, READY, STARTING, RUNNING, FINISHED, FAILED, STOPPED = (
    "queued", "uploading", "ready", "starting", "running", "finished", "failed", "stopped")


@dataclass
class Job:
    """One script for one car; `group` is the key of the dispatch whose jobs must start together
    (`group_name` plus the attempt number), `group_name` the name the caller gave it."""

    car: str
    script: S.Script
    group: str | None = None
    group_name: str | None = None
    label: str = ""
    needs_tracking: bool = True
    state: str = QUEUED
    reason: str = ""
    upload: Op | None = None
    start: Op | None = None
    watch: ScriptWatch | None = None
    started_at: float | None = None
    finished_at: float | None = None
    waiting: str | None = None          # what the job waits for before its start ("fresh pose", "partners")
    wait_deadline: float = 0.0


class ScriptIds:
    """Unique script ids for a run: `base` (e.g. from the run's start time) plus a counter, < 2**24."""

    def __init__(self, base: int = 1) -> None:
        self.next = max(1, base % S.MAX_SCRIPT_ID)

    def __call__(self) -> int:
        sid = self.next
        self.next = self.next + 1 if self.next + 1 < S.MAX_SCRIPT_ID else 1
        return sid


class Dispatcher:
    """Runs each car's job queue against its CarSession; `poll(now)` once per cycle, after the links."""

    def __init__(self, sessions: dict[str, CarSession], monitor: MonitorConfig | None = None,
                 pose_age: Callable[[str, float], float | None] | None = None,
                 on_event: Callable[[Event], None] | None = None) -> None:
        self.sessions = sessions
        self.monitor = monitor or MonitorConfig()
        self.pose_age = pose_age or (lambda car, now: None)
        self.on_event = on_event or (lambda ev: None)
        self.queues: dict[str, deque[Job]] = {c: deque() for c in sessions}
        self.history: list[Job] = []
        self.groups: dict[str, list[Job]] = {}      # group key -> the jobs of that one dispatch
        self._attempts: dict[str, int] = {}          # group name -> dispatches so far
        self.stopped: str | None = None

    # --- plan input -----------------------------------------------------------------------------
    def dispatch(self, car: str, script: S.Script, *, label: str = "", needs_tracking: bool = True) -> Job:
        """One script for `car`, queued after its earlier ones."""
        return self._queue(Job(car, script, label=label, needs_tracking=needs_tracking))

    def dispatch_group(self, scripts: dict[str, S.Script], group: str, label: str = "") -> list[Job]:
        """Coordinated scripts (e.g. anchor + follower): uploaded to all, then started together.

        The jobs form a new group keyed `group#N` (N: this name's attempt), whatever came before."""
        if len(scripts) < 2:
            raise ValueError(f"group {group!r} needs two or more cars, got {', '.join(scripts) or 'none'}")
        for car in scripts:
            self._check_car(car)
        n = self._attempts[group] = self._attempts.get(group, 0) + 1
        key = f"{group}#{n}"
        jobs = [self._queue(Job(car, s, key, group, label)) for car, s in scripts.items()]
        self.groups[key] = jobs
        return jobs

    def _check_car(self, car: str) -> None:
        if car not in self.sessions:
            raise ValueError(f"unknown car {car!r}; known: {', '.join(self.sessions)}")
        if self.stopped:
            raise RuntimeError(f"dispatcher stopped ({self.stopped}); make a new one to continue")

    def _queue(self, job: Job) -> Job:
        self._check_car(job.car)
        self.queues[job.car].append(job)
        self.history.append(job)
        return job

    # --- cycle ----------------------------------------------------------------------------------
    def poll(self, now: float) -> None:
        for s in self.sessions.values():
            for ev in s.drain_events():
                self.on_event(ev)
        if self.stopped:
            return
        for car, q in self.queues.items():
            if q:
                self._step(now, car, q[0])
        self._start_ready_groups(now)
        for q in self.queues.values():
            while q and q[0].state in (FINISHED, FAILED, STOPPED):
                q.popleft()

    def _step(self, now: float, car: str, job: Job) -> None:
        s = self.sessions[car]
        if job.state in (QUEUED, UPLOADING, READY) and s.lost:
            return                                              # paused: nothing new goes to a lost car
        if job.state == QUEUED:
            job.upload = s.upload(now, job.script.script_id, S.to_mission_items(job.script, *s.target))
            job.state = UPLOADING
            self._note(now, car, "dispatch", script_id=job.script.script_id, label=job.label, group=job.group,
                       segments=len(job.script.segments))
        if job.state == UPLOADING and job.upload is not None and job.upload.done:
            if job.upload.ok:
                job.state = READY
            elif s.lost:
                job.state, job.upload = QUEUED, None            # retry once the link is back (same id)
            else:
                self._fail(now, job, f"upload failed: {job.upload.error}")
                return
        if job.state == READY and job.group is None and self._pose_ready(now, job):
            self._start(now, job)
        if job.state == STARTING and job.start is not None and job.start.done:
            if job.start.ok:
                job.state = RUNNING
            else:
                self._fail(now, job, f"start failed: {job.start.error}")
                return
        if job.state in (STARTING, RUNNING) and job.watch is not None:
            v = job.watch.check(now, s, self.pose_age(car, now))
            if v.state == DONE:
                job.state, job.finished_at = FINISHED, now
                self._note(now, car, "script_done", script_id=job.script.script_id, label=job.label)
            elif v.state in BAD and v.state != LINK_LOST:
                self._fail(now, job, f"{v.state}: {v.reason}")
            elif v.state == LINK_LOST and job.reason != LINK_LOST:
                job.reason = LINK_LOST                          # the car's own GCS failsafe stops it
                self._note(now, car, "paused", script_id=job.script.script_id, reason="link lost")

    def _start_ready_groups(self, now: float) -> None:
        heads = [q[0] for q in self.queues.values() if q]
        groups = {j.group for j in heads if j.group is not None and j.state == READY}
        for g in sorted(groups):
            members = self.groups[g]
            waiting = [j for j in members if j.state == READY and self._at_head(j)]
            others = [j for j in members if all(j is not w for w in waiting)]
            gone = [j for j in members if j.state in (FINISHED, FAILED, STOPPED) and j.start is None]
            if gone:                                # that part will never start, so the group cannot
                self._fail(now, waiting[0], f"group start: {gone[0].car}'s part ended ({gone[0].state}: "
                                            f"{gone[0].reason or 'no reason'}) before the group started")
                continue
            if len(waiting) == len(members):
                ready = [self._pose_ready(now, j) for j in members]
                if all(ready):
                    for j in members:
                        self._start(now, j)
                continue
            lead = waiting[0]
            if lead.waiting != "partners":
                budget = max(self._ahead(j) for j in others) + self.monitor.group_start_slack
                self._wait(now, lead, "partners", budget, partners=[j.car for j in others])
            elif now > lead.wait_deadline:
                late = [j.car for j in others]
                self._fail(now, lead, f"group start: {', '.join(late)} not ready by the wait's deadline")

    def _at_head(self, job: Job) -> bool:
        q = self.queues[job.car]
        return bool(q) and q[0] is job

    def _ahead(self, job: Job) -> float:
        """Seconds of scripts queued before `job` on its car (their summed segment timeouts), itself included
        (its upload and start are part of the wait)."""
        total = 0.0
        for j in self.queues[job.car]:
            total += sum(s.timeout for s in j.script.segments) if j is not job else 0.0
            if j is job:
                break
        return total

    def _pose_ready(self, now: float, job: Job) -> bool:
        """True once the car's tracked pose is fresh enough to start on; fails the job after the wait's deadline."""
        age = self.pose_age(job.car, now) if job.needs_tracking else None
        if age is None or age <= self.monitor.start_pose_age:
            job.waiting = None if job.waiting == "fresh pose" else job.waiting
            return True
        if job.waiting != "fresh pose":
            self._wait(now, job, "fresh pose", self.monitor.start_pose_wait, pose_age_s=round(age, 3))
        elif now > job.wait_deadline and job.state == READY:
            self._fail(now, job, f"tracking_lost: no pose of {job.car} fresher than "
                                 f"{self.monitor.start_pose_age:g} s within {self.monitor.start_pose_wait:g} s "
                                 f"of the start (last {age:.2f} s old)")
        return False

    def _wait(self, now: float, job: Job, what: str, within: float, **data: Any) -> None:
        job.waiting, job.wait_deadline = what, now + within
        self._note(now, job.car, "wait", what=what, script_id=job.script.script_id, label=job.label,
                   group=job.group, within_s=round(within, 1), **data)

    def _start(self, now: float, job: Job) -> None:
        s = self.sessions[job.car]
        job.start = s.start(now, job.script.script_id)
        job.state, job.started_at = STARTING, now
        job.watch = ScriptWatch(job.script.script_id, now, self.monitor, job.needs_tracking)

    def _fail(self, now: float, job: Job, why: str) -> None:
        was_started = job.start is not None
        job.state, job.reason, job.finished_at = FAILED, why, now
        if was_started:                                         # stalled / tracking lost: make the car hold
            self.sessions[job.car].abort(now, job.script.script_id)
        self._note(now, job.car, "script_failed", script_id=job.script.script_id, label=job.label, reason=why)
        if job.group is not None:                               # the partner cannot go on alone
            for j in self.groups[job.group]:
                if j is not job and j.state not in (FINISHED, FAILED, STOPPED):
                    if j.start is not None:
                        self.sessions[j.car].abort(now, j.script.script_id)
                    j.state, j.reason, j.finished_at = FAILED, f"partner {job.car} failed", now

    # --- stopping -------------------------------------------------------------------------------
    def stop_all(self, now: float, reason: str) -> list[Op]:
        """Emergency stop to every car (queued before anything else) and drop every queued job."""
        ops = [s.emergency_stop(now) for s in self.sessions.values()]
        self.cancel_all(now, reason)
        self._note(now, "*", "stop_all", reason=reason)
        return ops

    def disarm_all(self, now: float, reason: str) -> list[Op]:
        """The run ends without its task (the executive's decision, e.g. a fence stop): every car is
        disarmed (its script aborted, its motors off; not latched, unlike `stop_all`) and every queue dropped."""
        ops = [s.disarm(now) for s in self.sessions.values()]
        self.cancel_all(now, reason)
        self._note(now, "*", "disarm_all", reason=reason)
        return ops

    def cancel_all(self, now: float, reason: str) -> None:
        """Drop every queued job; nothing is dispatched any more."""
        self.stopped = reason
        for q in self.queues.values():
            for j in q:
                if j.state not in (FINISHED, FAILED):
                    j.state, j.reason, j.finished_at = STOPPED, reason, now
            q.clear()

    def camera_lost(self, now: float) -> list[Op]:
        return self.stop_all(now, "camera lost")

    # --- status ---------------------------------------------------------------------------------
    def idle(self) -> bool:
        return all(not q for q in self.queues.values())

    def failed(self) -> list[Job]:
        return [j for j in self.history if j.state == FAILED]

    def _note(self, now: float, car: str, kind: str, **data: Any) -> None:
        self.on_event(Event(now, car, kind, data))

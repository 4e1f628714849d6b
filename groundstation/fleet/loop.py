"""One call per cycle for a whole run: poll every car link, feed poses, run the dispatcher, log.

Why: the HIL orchestrator (simulated time) and the lab loop (wall clock) both need the same
sequence each cycle; `Fleet.poll(now)` is it, and it never blocks.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from groundstation.errors import LinkError
from groundstation.fleet.dispatch import Dispatcher
from groundstation.fleet.keeper import HeartbeatKeeper
from groundstation.fleet.link import CarLink
from groundstation.fleet.monitor import MonitorConfig
from groundstation.fleet.records import RunRecorder
from groundstation.fleet.session import Event, PoseFeed
from groundstation.fleet.wire import ENTITY_OWN, ENTITY_PARTNER, ENTITY_TARGET
from groundstation.geometry import Pose


@dataclass(frozen=True)
class Assignment:
    """Whose poses a car gets besides its own: its target object and its partner car (ids or None)."""

    target: str | None = None
    partner: str | None = None


class Fleet:
    """Links + dispatcher + recorder of one run."""

    def __init__(self, links: Mapping[str, CarLink], recorder: RunRecorder | None = None,
                 monitor: MonitorConfig | None = None, pose_log_hz: float = 0.0) -> None:
        self.links = dict(links)
        self.recorder = recorder
        lock = threading.Lock()                   # one recorder for every link: one lock for their writes
        for i, link in enumerate(self.links.values()):
            link.link_id, link.io_lock = i, lock
        self.keeper: HeartbeatKeeper | None = None
        self.dispatcher = Dispatcher({k: v.session for k, v in self.links.items()}, monitor,
                                     pose_age=self.pose_age, on_event=self._event)
        self.assignments: dict[str, Assignment] = {k: Assignment() for k in self.links}
        self.seen: dict[str, float] = {}          # entity id -> time of its last tracked pose
        self.link_errors: dict[str, str] = {}
        self._pose_log_period = 1.0 / pose_log_hz if pose_log_hz > 0 else float("inf")
        self._next_pose_log = 0.0

    def assign(self, car: str, target: str | None = None, partner: str | None = None) -> None:
        self.assignments[car] = Assignment(target, partner)

    def feed_poses(self, now: float, poses: Mapping[str, Pose], stopped: Mapping[str, bool] | None = None,
                   captured: float | Mapping[str, float] | None = None) -> None:
        """Tracked poses this cycle (entity id -> x, y, theta) go to every car that needs them.

        `captured` is the time (same clock as `now`) of the camera frame they come from, one for all
        or one per entity; default `now`. `seen` keeps each entity's capture time (the guards and the
        monitor judge tracking by it). A pose is forwarded once per capture, so feeding the same frame
        every cycle is fine."""
        stopped = stopped or {}

        def at(eid: str) -> float:
            if captured is None:
                return now
            if isinstance(captured, Mapping):
                return float(captured.get(eid, now))
            return float(captured)

        for eid in poses:
            self.seen[eid] = max(self.seen.get(eid, -1e18), at(eid))
        for car, link in self.links.items():
            a = self.assignments.get(car, Assignment())
            for entity, eid in ((ENTITY_OWN, car), (ENTITY_TARGET, a.target), (ENTITY_PARTNER, a.partner)):
                if eid is not None and eid in poses:
                    x, y, th = poses[eid]
                    link.session.set_pose(entity, PoseFeed(x, y, th, stopped=bool(stopped.get(eid)), at=at(eid)))
        # Why optional (off by default): the runtime records what the tracker knows, with capture times
        if self.recorder is not None and self._pose_log_period != float("inf") and now >= self._next_pose_log:
            self._next_pose_log = now + self._pose_log_period
            self.recorder.event(now, "poses", entities={k: [round(v, 4) for v in p] for k, p in poses.items()})

    def tracked(self, captured: Mapping[str, float]) -> None:
        """Capture times of every entity's newest tracked pose, fresh enough to forward or not.

        Why: `seen` judges tracking (the monitor's `tracking_lost`, the start gate); a pose too old to
        forward (`fresh_for`) is still a tracked car. Under load the tracker lagged 0.3-0.6 s behind
        the camera, no pose counted as fresh, and running scripts failed "pose is 1.0 s old" on cars
        that were tracked all along (issue 30); whether the car has poses enough is its own failsafe's
        call (FS_POSE_TIMEOUT)."""
        for eid, t in captured.items():
            self.seen[eid] = max(self.seen.get(eid, -1e18), float(t))

    def pose_age(self, car: str, now: float) -> float | None:
        """Age of the oldest pose the car depends on (its own and its target's); None if never seen."""
        ids = [car] + ([self.assignments[car].target] if self.assignments.get(car, Assignment()).target else [])
        ages = [now - self.seen[i] for i in ids if i in self.seen]
        return max(ages) if ages else None

    def poll(self, now: float) -> None:
        for car, link in self.links.items():
            try:
                link.poll(now)
            except LinkError as exc:               # the session's health marks it lost after the timeout
                if car not in self.link_errors:
                    self.link_errors[car] = str(exc)
                    self._event(Event(now, car, "link_error", {"error": str(exc)}))
        self.dispatcher.poll(now)

    def interrupt(self, now: float, reason: str = "operator interrupt") -> dict[str, Any]:
        """Emergency stop to every car now; returns each car's stop Op (done once acknowledged)."""
        ops = self.dispatcher.stop_all(now, reason)
        for link in self.links.values():            # push the stop out now rather than next cycle
            try:
                link.poll(now)
            except LinkError:
                pass
        return dict(zip(self.links, ops, strict=False))

    def disarm_all(self, now: float, reason: str) -> dict[str, Any]:
        """Disarm every car now (the run ended without its task); each car's disarm Op (done once acknowledged)."""
        ops = self.dispatcher.disarm_all(now, reason)
        for link in self.links.values():
            try:
                link.poll(now)
            except LinkError:
                pass
        return dict(zip(self.links, ops, strict=False))

    def keep_heartbeats(self, clock: Callable[[], float], max_gap: float = 0.25) -> HeartbeatKeeper:
        """Start the heartbeat keeper (wall-clock runs only; fleet/keeper.py says why)."""
        if self.keeper is None:
            self.keeper = HeartbeatKeeper(self.links, clock, max_gap=max_gap).start()
        return self.keeper

    def close(self) -> None:
        if self.keeper is not None:
            self.keeper.stop()
        for link in self.links.values():
            link.close()

    def _event(self, ev: Event) -> None:
        if self.recorder is not None:
            self.recorder.event(ev.t, ev.kind, car=ev.car, **ev.data)

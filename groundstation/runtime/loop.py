"""The ground-station runtime: one control cycle, written once for `tailbot sim`, `tailbot run`,
`tailbot sim serve`'s clients and both loop calibration executors.

One cycle: let the clock move one cycle on (wall clock: sleep; HIL: lockstep) -> read what the pose
source knows -> feed the fleet the fresh poses -> poll the links -> update the executive -> check
the guards -> record poses -> report progress. A guard that trips, the time budget and the
operator's Ctrl-C all end the run the same way (`stop_all`): every car gets an emergency stop, the
loop keeps polling until each car acknowledged it (or `stop_wait` passed), then the executive is
stopped with the reason. ArduPilot's model: one vehicle code, SITL is only a backend.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from groundstation.geometry import Pose
from groundstation.operator_stop import OperatorStop
from groundstation.runtime.clocks import Clock
from groundstation.runtime.guards import Guards
from groundstation.runtime.poses import PoseSample, PoseSource


class Executive(Protocol):
    """Single-object, multi-object and calibration executives: one `update` a cycle, never blocking."""

    @property
    def done(self) -> bool: ...

    def update(self, now: float, poses: Mapping[str, Pose], stopped: Mapping[str, bool]) -> Any: ...

    def stop(self, now: float, reason: str) -> None: ...

    def progress_line(self, known: Mapping[str, Pose], ages: Mapping[str, float] | None = None) -> str: ...


@dataclass(frozen=True)
class LoopConfig:
    cycle: float = 0.02            # s between cycles (of the runtime clock)
    fresh_for: float = 0.25        # s: an entity's pose older than this is not acted on
    forward_for: float = 0.5       # s: a pose up to this old (the sessions' own pose_max_age) still reaches a car ...
    lifeline_after: float = 0.5    # s: ... once nothing fresher reached it for this long (half its 1 s FS_POSE_TIMEOUT).
    #                                Why: a tracker 0.25-0.3 s behind the camera (1920x1080 frames, a machine at load 4)
    #                                forwarded no pose for 1 s mid-tow and both cars stopped on POSE_LOST (issue 30);
    #                                but a stale fix, applied with the car's constant POSE_LAG, pulls its estimate back
    #                                along the path, so it is only a lifeline, never the rule
    stop_wait: float = 1.0         # s to wait for every car to acknowledge an emergency stop
    progress_every: float = 5.0    # s between progress lines (0: none)
    pose_log_hz: float = 10.0      # `poses` records per second (only when something new was tracked)
    stall_after: float = 0.5       # s: an executive update this long is recorded as a `loop_stall`


@dataclass
class RunEnd:
    """How the loop ended: `kind` is "done", a guard's kind, "operator" or "source"."""

    kind: str = "done"
    reason: str = ""
    acked: dict[str, bool] = field(default_factory=dict)


class StopRequests:
    """Stop requests from another thread (the live view's buttons), taken by the loop between cycles.

    Why a queue of flags and not a call: the loop is the only thread that talks to the links, so a
    request from the web server is handled exactly like Ctrl-C's flag, through `stop_all` (or, for
    one car, `stop_car`), at the next cycle boundary.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pending: list[tuple[str | None, str]] = []

    def request(self, car: str | None, reason: str) -> None:
        """`car` None: stop every car and end the run; else emergency-stop that car only."""
        with self._lock:
            self._pending.append((car, reason))

    def take(self) -> list[tuple[str | None, str]]:
        with self._lock:
            out, self._pending = self._pending, []
        return out


Observer = Callable[["Runtime", float], None]


class Known:
    """The last tracked pose of every entity and its capture time: what progress and records report."""

    def __init__(self) -> None:
        self.poses: dict[str, Pose] = {}
        self.captured: dict[str, float] = {}

    def update(self, sample: PoseSample) -> None:
        self.poses.update(sample.poses)
        self.captured.update(sample.captured)

    def ages(self, now: float) -> dict[str, float]:
        return {k: max(0.0, now - t) for k, t in self.captured.items()}


class Runtime:
    """Runs one executive over a fleet, a clock and a pose source until done, a guard, or Ctrl-C."""

    def __init__(self, fleet: Any, executive: Executive, clock: Clock, poses: PoseSource, guards: Guards, *,
                 log: Any = None, config: LoopConfig | None = None,
                 on_cycle: Callable[[float], None] | None = None) -> None:
        self.fleet = fleet
        self.executive = executive
        self.clock = clock
        self.poses = poses
        self.guards = guards
        self.log = log                      # OperatorLog (or any recorder with event/say), or None
        self.cfg = config or LoopConfig()
        self.on_cycle = on_cycle
        self.observers: list[Observer] = []     # called after every cycle (the live view); never block
        self.stop_requests = StopRequests()
        self._car_stops: dict[str, Any] = {}    # car -> its pending emergency-stop Op (per-car stops)
        self.known = Known()
        self.cycles = 0
        self.end: RunEnd | None = None
        self._next_report = 0.0
        self._next_pose_log = 0.0
        self._unlogged = False
        self._fed_capture: dict[str, float] = {}    # per entity: the capture time last fed to the cars ...
        self._fed_at: dict[str, float] = {}         # ... and when (the lifeline's clock)

    # --------------------------------------------------------------------------------------- loop
    def run(self) -> RunEnd:
        """Cycle until the executive is done or the run is stopped; returns how it ended."""
        self.end = None
        with OperatorStop() as ctrl_c:
            while not self.executive.done:
                if ctrl_c.requested:
                    self._event(self.clock.now(), "interrupted",
                                reason="operator interrupt (Ctrl-C): every car stopped")
                    self.stop_all("interrupted by the operator", kind="operator",
                                  car_reason="operator interrupt (Ctrl-C)")
                    break
                if self._remote_stops():
                    break
                self.cycle()
        out = getattr(self.executive, "out", None)
        if self.end is None and out is not None and not out.success and hasattr(self.fleet, "disarm_all"):
            self.end = self._disarm_all(out.reason)
        return self.end or RunEnd("done", getattr(out, "reason", ""))

    def _disarm_all(self, reason: str) -> RunEnd:
        """The executive ended the run without its task (a fence stop, a car not back, a plan that did not
        reach the goal): no car may go on with a script it still runs, so every car is disarmed and its
        acknowledgement awaited, as `stop_all` does; not latched, so the next run arms as usual."""
        ops = self.fleet.disarm_all(self.clock.now(), reason) or {}
        _, acked = self._await_acks(ops, how="disarm")
        return RunEnd("done", reason, acked)

    def _await_acks(self, ops: dict[str, Any], **event: Any) -> tuple[float, dict[str, bool]]:
        """Poll the links until every car's stop/disarm `ops` is answered or `stop_wait` runs out, then log
        one `stop_acknowledged` event (with `event`'s extra fields); returns the time and who answered."""
        now = self.clock.now()
        waited = 0.0
        while ops and not all(op.done for op in ops.values()) and waited < self.cfg.stop_wait:
            now = self.clock.advance(self.cfg.cycle)
            waited += self.cfg.cycle
            self.fleet.poll(now)
        acked = {car: bool(op.done and op.ok) for car, op in ops.items()}
        self._event(now, "stop_acknowledged", acked=", ".join(c for c, ok in acked.items() if ok) or "no car",
                    unacked=("; no answer from " + ", ".join(c for c, ok in acked.items() if not ok))
                    if not all(acked.values()) else "", cars=acked, **event)
        return now, acked

    def cycle(self) -> None:
        """One control cycle (see the module docstring)."""
        now = self.clock.advance(self.cfg.cycle)
        self.cycles += 1
        sample = self.poses.read(now)
        self.known.update(sample)
        fresh = sample.fresh(now, self.cfg.fresh_for)
        tracked = getattr(self.fleet, "tracked", None)
        if tracked is not None:
            tracked(sample.captured)
        fwd = self._to_forward(now, sample)
        self.fleet.feed_poses(now, fwd.poses, fwd.stopped, captured=fwd.captured)
        self.fleet.poll(now)
        self.executive.update(now, fresh.poses, fresh.stopped)
        took = self.clock.now() - now
        stalled = took > self.cfg.stall_after
        if stalled:
            self._event(now, "loop_stall", seconds=round(took, 3), state=str(getattr(self.executive, "state", "")))
        if self.on_cycle is not None:
            self.on_cycle(now)
        self._record_poses(now, sample.new)
        if not self.executive.done:
            if sample.ended is not None:
                self.stop_all(f"{sample.ended}; every car was stopped", kind="source")
            elif not stalled:
                # after a stall the poses the guards judge are as old as the stall: the loop did not look
                # (the camera thread kept tracking), so they are judged next cycle, after a fresh read
                why = self.guards.check(now, getattr(self.fleet, "seen", {}),
                                        {c: link.session for c, link in self.fleet.links.items()})
                if why is not None:
                    self.stop_all(why, kind=self.guards.kind or "guard")
        self._progress(now)
        self._car_stop_acks(now)
        for obs in self.observers:
            obs(self, now)

    def _to_forward(self, now: float, sample: PoseSample) -> PoseSample:
        """The poses fed to the cars: every one `fresh_for` old, and one up to `forward_for` old of an entity
        that got nothing fresher for `lifeline_after` s (LoopConfig says why)."""
        cfg = self.cfg
        fwd = sample.fresh(now, max(cfg.forward_for, cfg.fresh_for))
        keep = [k for k, t in fwd.captured.items()
                if now - t <= cfg.fresh_for or now - self._fed_at.get(k, -math.inf) >= cfg.lifeline_after]
        for k in keep:
            if fwd.captured[k] > self._fed_capture.get(k, -math.inf):
                self._fed_capture[k], self._fed_at[k] = fwd.captured[k], now
        return PoseSample({k: fwd.poses[k] for k in keep}, {k: fwd.stopped.get(k, False) for k in keep},
                          {k: fwd.captured[k] for k in keep}, fwd.new, fwd.ended)

    # --------------------------------------------------------------------------------------- stopping
    def _remote_stops(self) -> bool:
        """Handle the stop requests of another thread; True when the run was ended (stop all)."""
        for car, reason in self.stop_requests.take():
            if car is None:
                self._event(self.clock.now(), "interrupted", reason=reason)
                self.stop_all(reason, kind="operator", car_reason=reason)
                for obs in self.observers:
                    obs(self, self.clock.now())
                return True
            self.stop_car(car, reason)
        return False

    def stop_car(self, car: str, reason: str) -> None:
        """Emergency stop to one car (latched in its firmware); the run goes on with the others and
        `stop_acknowledged` is recorded when the car answers."""
        link = self.fleet.links.get(car)
        if link is None:
            self._event(self.clock.now(), "stop_refused", car=car, reason=f"no car {car!r} in this run")
            return
        now = self.clock.now()
        self._event(now, "stop_car", car=car, reason=reason)
        self._car_stops[car] = link.session.emergency_stop(now)

    def _car_stop_acks(self, now: float) -> None:
        for car, op in list(self._car_stops.items()):
            if op.done:
                del self._car_stops[car]
                self._event(now, "stop_acknowledged", acked=car if op.ok else "no car",
                            unacked="" if op.ok else f"; no answer from {car}", cars={car: bool(op.ok)})

    def stop_all(self, reason: str, kind: str = "stop", car_reason: str | None = None) -> RunEnd:
        """Emergency stop to every car, wait for the acknowledgements, then stop the executive."""
        ops = self.fleet.interrupt(self.clock.now(), car_reason or reason) or {}
        now, acked = self._await_acks(ops)
        self.executive.stop(now, reason)
        self.end = RunEnd(kind, reason, acked)
        return self.end

    # --------------------------------------------------------------------------------------- reporting
    def _record_poses(self, now: float, new: bool) -> None:
        """A `poses` record (at most `pose_log_hz`) of what is known, with each entity's capture time."""
        self._unlogged = self._unlogged or new
        if (self.log is None or not self._unlogged or not self.known.poses or now < self._next_pose_log
                or self.cfg.pose_log_hz <= 0):
            return
        self._next_pose_log = now + 1.0 / self.cfg.pose_log_hz
        self._unlogged = False
        k = self.known
        self.log.event(now, "poses", entities={e: [round(v, 4) for v in p] for e, p in k.poses.items()},
                       captured={e: round(t, 4) for e, t in k.captured.items()})

    def _progress(self, now: float) -> None:
        if self.cfg.progress_every <= 0 or self.log is None or now < self._next_report:
            return
        self._next_report = now + self.cfg.progress_every
        say = getattr(self.log, "say", None)
        if say is not None:
            say(now, self.executive.progress_line(self.known.poses, self.known.ages(now)))

    def _event(self, now: float, kind: str, **data: Any) -> None:
        if self.log is not None:
            self.log.event(now, kind, **data)

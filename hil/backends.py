"""The HIL's backends of the ground-station runtime: the lockstep clock and the pose sources.

Why: `tailbot sim` and the `hil` calibration executor run the same `groundstation.runtime.Runtime`
as `tailbot run`; only these differ (ArduPilot's SITL is likewise a HAL backend, not a second
vehicle code). Poses come from the Tracker on rendered frames, or from physics truth (--no-camera).
"""

from __future__ import annotations

from typing import Any

from groundstation.geometry import RestDetector
from groundstation.runtime.poses import PoseSample, TrackerPoses
from groundstation.scenario import Scenario


class LockstepClock:
    """Simulated time: `advance(dt)` steps physics, firmware, radio and camera together."""

    label = "sim"

    def __init__(self, orch: Any, injector: Any = None, tick_ahead: bool = False) -> None:
        """`tick_ahead`: start the firmware ticks of the next instant before returning
        (Orchestrator.send_ahead), so they run while the ground station computes its cycle; the
        same results, sooner. Not with injected reboots or wheel stalls (they move the rig between
        cycles): then it stays off."""
        self.orch = orch
        self.injector = injector
        plan = getattr(injector, "plan", None)
        self.tick_ahead = tick_ahead and not (plan is not None and (plan.reboots or plan.stalls))

    def now(self) -> float:
        return self.orch.clock.now()

    def advance(self, dt: float) -> float:
        if self.injector is not None:
            self.injector.before_step(self.orch.clock.now())
        self.orch.step_until(self.orch.clock.now() + dt)
        if self.tick_ahead:
            self.orch.send_ahead()
        return self.orch.clock.now()


class TruthPoses:
    """Physics truth as the tracked state (--no-camera); 'stopped' from a rest detector."""

    def __init__(self, orch: Any, injector: Any = None) -> None:
        self.orch = orch
        self.injector = injector
        self.rest = RestDetector()

    def read(self, now: float) -> PoseSample:
        if self.injector is not None and not self.injector.frame_ok(now):
            return PoseSample()
        poses = self.orch.world.poses()
        return PoseSample(poses, self.rest.update(now, poses), {k: now for k in poses}, True)

    def close(self) -> None:
        pass


def pose_source(sc: Scenario, orch: Any, camera: bool, injector: Any = None) -> Any:
    """Tracker on the orchestrator's rendered frames, or physics truth."""
    if not camera:
        return TruthPoses(orch, injector)
    from groundstation.tracking import Tracker

    src = LockstepTrackerPoses(orch, Tracker(sc, orch.camera_intrinsics),
                               frame_ok=injector.frame_ok if injector is not None else None)
    orch.on_frame(src.frame, ahead=src.track)     # tracked in the camera thread, published at delivery
    orch.defer_frames = True                      # ... or, if still tracking then, at the next read
    return src


class LockstepTrackerPoses(TrackerPoses):
    """TrackerPoses that first takes the orchestrator's due frame (Orchestrator.defer_frames)."""

    def __init__(self, orch: Any, tracker: Any, frame_ok: Any = None) -> None:
        super().__init__(tracker, frame_ok=frame_ok)
        self.orch = orch

    def read(self, now: float) -> PoseSample:
        self.orch.deliver_due()
        return super().read(now)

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

    def __init__(self, orch: Any, injector: Any = None) -> None:
        self.orch = orch
        self.injector = injector

    def now(self) -> float:
        return self.orch.clock.now()

    def advance(self, dt: float) -> float:
        if self.injector is not None:
            self.injector.before_step(self.orch.clock.now())
        self.orch.step_until(self.orch.clock.now() + dt)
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

    src = TrackerPoses(Tracker(sc, orch.camera_intrinsics),
                       frame_ok=injector.frame_ok if injector is not None else None)
    orch.on_frame(src.frame)
    return src

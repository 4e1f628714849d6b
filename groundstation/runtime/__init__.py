"""One ground-station runtime for every entry point (`tailbot sim`, `tailbot run`, calibration loops).

Backends: clocks (`WallClock` here, `hil.backends.LockstepClock`), pose sources (`TrackerPoses`,
`CameraPoses` here, `hil.backends.TruthPoses`). Guards and the stop path live in it once.
"""

from groundstation.geometry import RestDetector
from groundstation.runtime.clocks import Clock, WallClock
from groundstation.runtime.guards import GuardConfig, Guards
from groundstation.runtime.loop import Executive, Known, LoopConfig, RunEnd, Runtime
from groundstation.runtime.operator import OPERATOR_EVENTS, OperatorLog
from groundstation.runtime.poses import CameraPoses, PoseSample, PoseSource, TrackerPoses

__all__ = ["CameraPoses", "Clock", "Executive", "GuardConfig", "Guards", "Known", "LoopConfig", "OPERATOR_EVENTS",
           "OperatorLog", "PoseSample", "PoseSource", "RestDetector", "RunEnd", "Runtime", "TrackerPoses",
           "WallClock"]

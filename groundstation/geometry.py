"""The ground station's plane-geometry vocabulary: `Pose`, `Point`, angle wrapping, rest detection.

Why: these were declared a dozen times across tracking, planning, fleet, runtime and HIL code; one
module keeps them one fact. Angle wrapping itself lives in `protocol.geometry`, shared with the car.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping

import numpy as np

from protocol.geometry import PI, TWO_PI, wrap

Pose = tuple[float, float, float]       # x (m), y (m), heading (rad), world frame
Point = tuple[float, float]             # x (m), y (m)

__all__ = ["PI", "TWO_PI", "Point", "Pose", "RestDetector", "wrap", "wrap_array"]


def wrap_array(a: np.ndarray | float) -> np.ndarray:
    """Angles wrapped to [-pi, pi), element-wise (the vectorised form used on sample sets)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


class RestDetector:
    """'Object stopped' from a pose history: moved at most `speed` m/s (+2 mm) over the last `dwell` s.

    Why: when poses come from physics rather than the tracker (whose filter reports rest itself),
    the executive still needs to know when a pushed object has settled.
    """

    def __init__(self, speed: float = 0.02, dwell: float = 0.5) -> None:
        self.speed, self.dwell = speed, dwell
        self.hist: dict[str, deque[tuple[float, Pose]]] = {}

    def update(self, now: float, poses: Mapping[str, Pose]) -> dict[str, bool]:
        out = {}
        for k, p in poses.items():
            h = self.hist.setdefault(k, deque())
            h.append((now, p))
            while h and now - h[0][0] > self.dwell:
                h.popleft()
            t0, p0 = h[0]
            span = now - t0
            moved = math.hypot(p[0] - p0[0], p[1] - p0[1])
            out[k] = span >= self.dwell * 0.9 and moved <= self.speed * max(span, 1e-9) + 0.002
        return out

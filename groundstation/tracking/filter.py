"""Per-entity pose filter: constant-velocity Kalman filter on (x, y, theta) with real timestamps,
a "stopped" detector over a dwell window, and occlusion handling (coast, then lost).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from groundstation.geometry import wrap


@dataclass(frozen=True)
class FilterConfig:
    accel_sigma: float = 3.0        # m/s^2 white-noise acceleration (cars brake/strike hard)
    alpha_sigma: float = 20.0       # rad/s^2
    pos_sigma: float = 0.002        # m, measurement noise of one tag pose
    theta_sigma: float = 0.006      # rad
    stop_speed: float = 0.02        # m/s: "stopped" when slower than this ...
    stop_omega: float = 0.10        # rad/s ...
    dwell: float = 0.5              # s ... for this long
    noise_tol: float = 0.004        # m, position jitter tolerated inside the dwell window
    coast: float = 0.5              # s without a measurement before an entity is "lost"
    gate: float = 0.35              # m: a measurement farther than gate + speed * dt re-initialises the track


class PoseFilter:
    """Kalman filter with state [x, y, theta, vx, vy, omega]; theta is kept unwrapped internally."""

    def __init__(self, cfg: FilterConfig | None = None):
        cfg = cfg or FilterConfig()
        self.cfg = cfg
        self.x: np.ndarray | None = None
        self.P = np.eye(6)
        self.t: float | None = None
        self.last_seen: float | None = None
        self._window: collections.deque[tuple[float, float, float, float]] = collections.deque()
        self.R = np.diag([cfg.pos_sigma ** 2, cfg.pos_sigma ** 2, cfg.theta_sigma ** 2])
        self.H = np.hstack([np.eye(3), np.zeros((3, 3))])

    @property
    def initialised(self) -> bool:
        return self.x is not None

    def lost(self, t: float) -> bool:
        return self.last_seen is None or t - self.last_seen > self.cfg.coast

    def _init(self, z: np.ndarray, t: float) -> None:
        self.x = np.array([z[0], z[1], z[2], 0.0, 0.0, 0.0])
        self.P = np.diag([self.cfg.pos_sigma ** 2] * 2 + [self.cfg.theta_sigma ** 2] + [1.0, 1.0, 4.0])
        self.t = t
        self._window.clear()

    def predict(self, t: float) -> np.ndarray | None:
        """Advance to time t (no-op if t is not later) and return the predicted state."""
        if self.x is None or self.t is None:
            return None
        dt = t - self.t
        if dt <= 0:
            return self.x.copy()
        if self.lost(t):                      # a lost track holds still: no velocity extrapolation
            self.x[3:] = 0.0
        F = np.eye(6)
        F[0, 3] = F[1, 4] = F[2, 5] = dt
        q = np.array([self.cfg.accel_sigma, self.cfg.accel_sigma, self.cfg.alpha_sigma]) ** 2
        G = np.zeros((6, 3))
        G[0:3, 0:3] = np.eye(3) * (dt * dt / 2)
        G[3:6, 0:3] = np.eye(3) * dt
        Q = G @ np.diag(q) @ G.T
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + Q
        self.t = t
        return self.x.copy()

    def update(self, z, t: float) -> None:
        """Fuse a measured pose (x, y, theta) taken at time t."""
        z = np.asarray(z, dtype=np.float64)
        if self.x is None:
            self._init(z, t)
        else:
            dt = max(0.0, t - self.last_seen) if self.last_seen is not None else 0.0
            was_lost = self.lost(t)
            self.predict(t)
            speed = float(np.hypot(self.x[3], self.x[4]))
            if was_lost or np.hypot(z[0] - self.x[0], z[1] - self.x[1]) > self.cfg.gate + speed * dt:
                self._init(z, t)
            else:
                y = z - self.H @ self.x
                y[2] = wrap(y[2])
                S = self.H @ self.P @ self.H.T + self.R
                K = self.P @ self.H.T @ np.linalg.inv(S)
                self.x = self.x + K @ y
                self.P = (np.eye(6) - K @ self.H) @ self.P
        self.last_seen = t
        self._window.append((t, float(z[0]), float(z[1]), float(z[2])))
        while self._window and t - self._window[0][0] > self.cfg.dwell:
            self._window.popleft()

    def pose(self) -> tuple[float, float, float]:
        assert self.x is not None
        return float(self.x[0]), float(self.x[1]), wrap(float(self.x[2]))

    def velocity(self) -> tuple[float, float, float]:
        assert self.x is not None
        return float(self.x[3]), float(self.x[4]), float(self.x[5])

    def stopped(self, t: float) -> bool:
        """Slower than stop_speed / stop_omega over the whole last `dwell` seconds of measurements.

        Judged on the measurements themselves (spread around their mean within the window), not on
        the filter's velocity, which is noisier than a 1-2 cm/s threshold.
        """
        w = self._window
        if self.lost(t) or len(w) < 3 or w[-1][0] - w[0][0] < 0.8 * self.cfg.dwell:
            return False
        a = np.array(w)
        span = a[-1, 0] - a[0, 0]
        xy = a[:, 1:3]
        spread = float(np.max(np.linalg.norm(xy - xy.mean(axis=0), axis=1)))
        th = np.unwrap(a[:, 3])
        turn = float(np.max(np.abs(th - th.mean())))
        return (spread <= self.cfg.noise_tol + self.cfg.stop_speed * span / 2
                and turn <= math.radians(1.0) + self.cfg.stop_omega * span / 2)

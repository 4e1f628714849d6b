"""A simple kinematic bicycle world (no tail physics): the stand-in for hil/world.py.

Why: the single simulated vehicle (`tailbot sim vehicle`) and the firmware tests need a car that
responds to speed/steering commands before the pymunk world exists. Same API as
docs/interfaces.md section 5: set_command / step / sensors / poses / time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class CarState:
    """Mutable state of one car (rear-axle reference point)."""

    x: float
    y: float
    theta: float
    v: float = 0.0
    steer: float = 0.0
    odo: float = 0.0
    gyro: float = 0.0
    cmd_speed: float = 0.0
    cmd_steer: float = 0.0
    hook: int = 0
    hall: int = 0
    tail_len: float = 0.70
    trail: list = field(default_factory=list)


@dataclass(frozen=True)
class CarModel:
    """Vehicle constants: first-order speed lag, steering rate limit and lock, wheelbase."""

    wheelbase: float = 0.16
    speed_tau: float = 0.15
    steer_rate: float = 6.0
    steer_max: float = 0.6
    volts: float = 7.4
    erpm_per_mps: float = 9000.0


@dataclass
class KinematicWorld:
    """Cars as kinematic bicycles; objects are static poses (pushed by nothing)."""

    model: CarModel = field(default_factory=CarModel)
    cars: dict = field(default_factory=dict)
    objects: dict = field(default_factory=dict)
    time: float = 0.0

    def add_car(self, robot_id: object, x: float = 0.0, y: float = 0.0, theta: float = 0.0,
                tail_len: float = 0.70) -> None:
        c = CarState(x, y, theta, tail_len=tail_len)
        # the tail starts straight out behind the car
        c.trail = [(x - tail_len * math.cos(theta), y - tail_len * math.sin(theta)), (x, y)]
        self.cars[robot_id] = c

    def add_object(self, object_id: object, x: float, y: float, theta: float = 0.0) -> None:
        self.objects[object_id] = (x, y, theta)

    @classmethod
    def from_scenario(cls, scenario: object, seed: int = 0, params: object = None) -> KinematicWorld:
        w = cls()
        for r in getattr(scenario, "robots", ()):
            x, y, th = r.pose
            w.add_car(r.id, x, y, th, tail_len=r.tail.length)
        for o in getattr(scenario, "objects", ()):
            x, y, th = o.pose
            w.add_object(o.id, x, y, th)
        return w

    def _car(self, robot_id: object) -> CarState:
        try:
            return self.cars[robot_id]
        except KeyError:
            raise KeyError("no car %r in the world (have %s)" % (robot_id, ", ".join(map(str, self.cars)))) from None

    def set_command(self, robot_id: object, speed: float, steer: float, hook: int = 0) -> None:
        c = self._car(robot_id)
        c.cmd_speed = float(speed) if math.isfinite(speed) else 0.0
        c.cmd_steer = float(steer) if math.isfinite(steer) else 0.0
        c.hook = int(hook)

    def set_hall(self, robot_id: object, hall: int) -> None:
        """Test hook: the kinematic world has no tail, so the hall state is set from outside."""
        self._car(robot_id).hall = int(hall)

    def step(self, dt: float) -> None:
        m = self.model
        a = 1.0 - math.exp(-dt / m.speed_tau) if m.speed_tau > 0 else 1.0
        for c in self.cars.values():
            c.v += (c.cmd_speed - c.v) * a
            target = max(-m.steer_max, min(m.steer_max, c.cmd_steer))
            ds = m.steer_rate * dt
            c.steer += max(-ds, min(ds, target - c.steer))
            omega = c.v * math.tan(c.steer) / m.wheelbase
            mid = c.theta + 0.5 * omega * dt
            c.x += c.v * dt * math.cos(mid)
            c.y += c.v * dt * math.sin(mid)
            c.theta = math.atan2(math.sin(c.theta + omega * dt), math.cos(c.theta + omega * dt))
            c.odo += c.v * dt
            c.gyro = omega
            lx, ly = c.trail[-1]
            if math.hypot(c.x - lx, c.y - ly) >= 0.01:
                c.trail.append((c.x, c.y))
                self._trim(c)
        self.time += dt

    @staticmethod
    def _trim(c: CarState) -> None:
        length = 0.0
        for i in range(len(c.trail) - 1, 0, -1):
            length += math.hypot(c.trail[i][0] - c.trail[i - 1][0], c.trail[i][1] - c.trail[i - 1][1])
            if length > c.tail_len + 0.05:
                del c.trail[: i - 1]
                return

    def chain(self, robot_id: object) -> list[tuple[float, float]]:
        """A kinematic stand-in for the chain: the car's own path over the last tail length, tail end first."""
        c = self._car(robot_id)
        pts = c.trail[:-1] + [(c.x, c.y)]
        out = [pts[-1]]
        left = c.tail_len
        for i in range(len(pts) - 1, 0, -1):
            (x1, y1), (x0, y0) = pts[i], pts[i - 1]
            d = math.hypot(x1 - x0, y1 - y0)
            if d >= left:
                f = left / d if d > 0 else 0.0
                out.append((x1 + (x0 - x1) * f, y1 + (y0 - y1) * f))
                break
            out.append((x0, y0))
            left -= d
        out.reverse()
        return out

    def sensors(self, robot_id: object) -> dict:
        c = self._car(robot_id)
        m = self.model
        return {
            "odo": c.odo,
            "gyro": c.gyro,
            "hall": c.hall,
            "esc": {"rpm": c.v * m.erpm_per_mps, "volts": m.volts, "amps": abs(c.v) * 0.8},
        }

    def poses(self) -> dict:
        out = {rid: (c.x, c.y, c.theta) for rid, c in self.cars.items()}
        out.update(self.objects)
        return out

    def velocity(self, robot_id: object) -> tuple[float, float, float]:
        c = self._car(robot_id)
        return c.v * math.cos(c.theta), c.v * math.sin(c.theta), c.gyro

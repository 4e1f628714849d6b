"""Physical parameters of the HIL world, one frozen table with documented defaults.

The calibration work tunes these; a scenario overrides them from its `[hil.physics]` table
(unknown keys are rejected with the list of known ones, so a typo never silently does nothing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

from groundstation.errors import BadInput


@dataclass(frozen=True)
class PhysicsParams:
    """SI units. Defaults follow Kim 2017 (§3.2, §3.3.4) where the dissertation gives a value."""

    # -- floor / gravity
    g: float = 9.81                      # m/s², only used for friction forces (top-down: no gravity)
    mu_tail: float = 0.5952              # tail–floor Coulomb friction (dissertation μ_t)
    mu_object: float = 0.6655            # object–floor friction (dissertation μ_o)
    mu_robot: float = 0.8                # tyre traction: caps the car's drive/lateral force at μ_r·m·g
    # -- contact (Chipmunk multiplies the two shapes' values)
    tail_surface_friction: float = 0.8   # tail–object friction μ_ot = 0.8 × 0.8 = 0.64 (tuned: U1 rotation, §3.3.4)
    object_surface_friction: float = 0.8
    tail_tail_friction: float = 0.3      # chain on chain (docking: one tail slides along the other)
    wall_surface_friction: float = 0.5
    car_surface_friction: float = 0.6
    tail_elasticity: float = 0.2
    object_elasticity: float = 0.5
    wall_elasticity: float = 0.3
    # -- car geometry and drive (small RC car, 700 g, steering lock radius ≈ 0.23 m)
    car_length: float = 0.22
    car_width: float = 0.13
    wheelbase: float = 0.16
    max_steer: float = 0.60              # rad at lock: turning radius = wheelbase / tan(max_steer)
    steer_rate: float = 4.0              # servo slew limit, rad/s
    motor_tau: float = 0.08              # first-order ESC/motor lag, s
    accel_max: float = 4.0               # m/s², motor acceleration limit
    speed_max: float = 2.0               # m/s, speed limit (strikes run at ≥ 1.5 m/s)
    motor_force_max: float = 4.0         # N, motor thrust cap (combined with traction: min of both)
    # -- tail (chain): length/mass/links come from the scenario's Robot.tail
    tail_radius: float = 0.004           # collision radius of a chain link, m (35 g / 70 cm: a ~8 mm chain)
    tail_attach_offset: float = 0.0      # extra distance behind the rear bumper of the tail pin, m
    # -- magnets at the tail ends and the hook (buckle)
    magnet_capture: float = 0.03         # two free tail ends closer than this join, m
    magnet_break_force: float = 3.0      # N: a joined pair parts when the (filtered) pull exceeds this
    magnet_gap: float = 0.004           # slack of the joined magnets (tension-only joint), m
    magnet_rearm: float = 0.08           # ends must separate this far before they can rejoin, m
    hook_capture: float = 0.02           # armed end this close to its own tail hooks on, m
    hook_skip_links: int = 4             # the last links next to the end cannot be hooked onto
    force_filter_tau: float = 0.05       # s, low-pass on joint forces before the break test
    # -- sensors / ESC
    gyro_noise: float = 0.002            # rad/s standard deviation (seeded)
    odo_noise: float = 0.0               # m per metre travelled, standard deviation (seeded)
    battery_volts: float = 7.4
    battery_sag: float = 0.05            # V per A
    rpm_per_mps: float = 2800.0          # motor rpm per m/s wheel speed
    amps_idle: float = 0.2
    amps_per_newton: float = 1.2
    # -- solver
    dt: float = 0.002                    # physics substep, s (1–2 ms)
    iterations: int = 12
    collision_slop: float = 2e-4

    @property
    def turn_radius(self) -> float:
        """Radius of the car's circle at steering lock (the strike circle)."""
        return self.wheelbase / math.tan(self.max_steer)

    def validate(self) -> PhysicsParams:
        for f in fields(self):
            v = getattr(self, f.name)
            if not math.isfinite(float(v)):
                raise BadInput(f"[hil.physics] {f.name} = {v!r} must be finite")
            if f.name not in ("tail_attach_offset",) and float(v) < 0:
                raise BadInput(f"[hil.physics] {f.name} = {v!r} must be >= 0")
        if not 0.0002 <= self.dt <= 0.005:
            raise BadInput(f"[hil.physics] dt = {self.dt} s is outside 0.0002..0.005; use 0.001 or 0.002")
        if not 0 < self.max_steer < 1.4:
            raise BadInput(f"[hil.physics] max_steer = {self.max_steer} rad must be in (0, 1.4)")
        if self.iterations < 1:
            raise BadInput("[hil.physics] iterations must be >= 1")
        return self

    @classmethod
    def from_table(cls, table: dict[str, Any] | None, base: PhysicsParams | None = None) -> PhysicsParams:
        """Override `base` (defaults) from a TOML table such as the scenario's `[hil.physics]`."""
        base = base or cls()
        if not table:
            return base.validate()
        if not isinstance(table, dict):
            raise BadInput("[hil.physics] must be a table of parameter = value")
        known = {f.name: f for f in fields(cls)}
        kw: dict[str, Any] = {}
        for k, v in table.items():
            if k not in known:
                raise BadInput(f"[hil.physics] unknown parameter {k!r}; known: {', '.join(sorted(known))}")
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise BadInput(f"[hil.physics] {k} must be a number, got {v!r}")
            kw[k] = int(v) if known[k].type in ("int", int) else float(v)
        return replace(base, **kw).validate()

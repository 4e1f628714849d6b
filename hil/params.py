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
    # floor friction is not uniform (dust, wear, humidity, the chain's lie): every body's μ is scaled by
    # 1 + floor_mu_run_sd·z_run + floor_mu_body_sd·z_body (z standard normal, clipped at ±3, drawn per
    # world from its seed on a stream of their own: a run is still reproducible and the sensor noise
    # sequences are unchanged). 0 = a uniform floor.
    # The field defaults here are the `ideal` world (0: PhysicsParams() is exact); a scenario gets
    # DEFAULT_PROFILE = "lab" below (5 % per run, 10 % per body, with the car's and chain's sources; issue 28)
    # unless it names `profile = "ideal"`. Floor alone, 5 %/10 %: 20 U1 runs spread σ (1.5 cm, 0.3 cm,
    # 0.07 rad) and U2 (3.3 cm, 5.3 cm, 0.19 rad) instead of (0.2, 0.1, 0.04) / (0.4, 1.0, 0.03) (lab: U1
    # (2.3, 1.2, 0.14), U2 (11, 2.6, 0.65)), means within 2.1 cm (calibration/README.md "Fidelity").
    floor_mu_run_sd: float = 0.0         # relative σ shared by every body of one run (the floor patch)
    floor_mu_body_sd: float = 0.0        # relative σ of each body on its own (link, object)
    # -- run-to-run variation of the car and the chain (issue 28; seeded per world on a stream of its own,
    # like the floor: same seed, same run; 0 = off). Magnitudes and reasons: calibration/README.md "Lab-like
    # variability", the `lab` profile below.
    drive_speed_sd: float = 0.0          # relative σ of the wheel speed per run (battery charge, open-loop ESC gain)
    grip_run_sd: float = 0.0             # relative σ of the tyres' grip per run (dust on the tyres and floor)
    contact_mu_run_sd: float = 0.0       # relative σ of the chain–object contact friction per run (surface, dust)
    steer_trim_sd: float = 0.0           # rad, σ of the steering servo's centre offset per run (trim, linkage slop)
    # -- contact (Chipmunk multiplies the two shapes' values)
    tail_surface_friction: float = 0.8   # tail–object friction μ_ot = 0.8 × 0.8 = 0.64 (tuned: U1 rotation, §3.3.4)
    object_surface_friction: float = 0.8
    tail_tail_friction: float = 0.3      # chain on chain (docking: one tail slides along the other)
    wall_surface_friction: float = 0.5
    car_surface_friction: float = 0.6
    tail_elasticity: float = 0.2
    object_elasticity: float = 0.5
    wall_elasticity: float = 0.3
    # -- objects: how their mass sits on the floor. Kim's objects weigh 23-30 g at 7.5 cm radius and carry a
    # tag 5 cm up: light hollow bodies (a cup, a printed outline), not solid plates, so part of the mass
    # and of the floor contact is on the outline. The moment of inertia blends pymunk's plate moment with
    # the wall's (m r² for a ring vs m r²/2 for a disc) and the floor-friction torque arm (the radius of
    # gyration, as for every body) grows with it: a drag then rolls the object less and slides it more.
    # Tuned on the 30 g cylinder (20 runs, calibration/README.md "Fidelity", dissertation U1 26.9 cm /
    # 4.90 rad, U2 θ 4.51 cw = 1.77 ccw modulo 2π): shell 0 (solid disc) U1 22.0 cm / 5.27 rad, 0.2 24.1 /
    # 5.00, 0.3 24.9 / 4.92; but the heavier inertia spins a struck object less: U2 1.60 rad ccw at 0,
    # 1.39 at 0.2, 1.31 at 0.3 (0.46 from the must-show's 0.5 rad limit). 0.2 (a cup with a thick base)
    # keeps both well inside the must-show and every e2e scenario and bench/sim seed passing (a 0.3 variant
    # with the mean contact radius as torque arm lost one of 10 bench/sim seeds: object caught in the loop).
    object_shell: float = 0.2            # mass fraction on the outline wall (1 thin shell ... 0 solid plate)
    # -- car geometry and drive (small RC car, 700 g, steering lock radius ≈ 0.23 m)
    car_length: float = 0.22
    car_width: float = 0.13
    wheelbase: float = 0.16
    max_steer: float = 0.60              # rad at lock: turning radius = wheelbase / tan(max_steer)
    steer_rate: float = 4.0              # servo slew limit, rad/s
    motor_tau: float = 0.08              # first-order ESC/motor lag, s
    accel_max: float = 4.0               # m/s², motor acceleration limit
    speed_max: float = 2.0               # m/s, speed limit (strikes run at ≥ 1.5 m/s)
    # 1: the yaw rate follows the speed over the ground and is capped by the tyres' grip (u·ω ≤ F/m; a 1.5 m/s
    # strike circles at 0.29 m, not the 0.23 m lock radius). 0: yaw at the wheel-speed rate whatever the grip
    # (before issue 28, with motor_force_max 4: the car spun on a 0.14 m circle at 0.9 m/s in a strike and
    # hit the object with its body).
    yaw_grip_limit: int = 1
    # The drive joint caps drive and cornering force together (pymunk pivot), so its limit must be the tyres' grip
    # mu_robot·m·g (5.5 N for the 0.7 kg car), not the motor's thrust: at 4 N the car could not corner at more than
    # 5.7 m/s² (a 0.39 m circle at 1.5 m/s). The motor's own limits are accel_max and motor_tau.
    motor_force_max: float = 6.0         # N, motor thrust cap (combined with traction: min of both)
    # -- tail (chain): length/mass/links come from the scenario's Robot.tail
    tail_radius: float = 0.004           # collision radius of a chain link, m (35 g / 70 cm: a ~8 mm chain)
    # a chain laid on a floor is never perfectly straight: its links start bent by this σ (rad per link,
    # seeded on a stream of their own). Why: a perfectly straight pinned chain pushed end-on is a rigid strut
    # in the solver, so a car reversing with its tail end at a wall could not move (paper_obstacle's make-room
    # reverse timed out three times; issue 28); 0.002 rad (0.1°, the end ±3 mm off the line: the docking and
    # towing recipes need the tail straight behind the car, 0.005 broke one) lets it buckle as a real chain does.
    tail_lay_bend: float = 0.002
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

    profile: str = "ideal"               # the preset these values started from (PROFILES)

    @property
    def turn_radius(self) -> float:
        """Radius of the car's circle at steering lock (the strike circle)."""
        return self.wheelbase / math.tan(self.max_steer)

    def validate(self) -> PhysicsParams:
        if self.profile not in PROFILES:
            raise BadInput(f"[hil.physics] profile = {self.profile!r} is not known; use one of {', '.join(PROFILES)}")
        for f in fields(self):
            if f.name == "profile":
                continue
            v = getattr(self, f.name)
            if not math.isfinite(float(v)):
                raise BadInput(f"[hil.physics] {f.name} = {v!r} must be finite")
            if f.name not in ("tail_attach_offset",) and float(v) < 0:
                raise BadInput(f"[hil.physics] {f.name} = {v!r} must be >= 0")
        if not 0.0002 <= self.dt <= 0.005:
            raise BadInput(f"[hil.physics] dt = {self.dt} s is outside 0.0002..0.005; use 0.001 or 0.002")
        if not 0 < self.max_steer < 1.4:
            raise BadInput(f"[hil.physics] max_steer = {self.max_steer} rad must be in (0, 1.4)")
        if self.object_shell > 1:
            raise BadInput(f"[hil.physics] object_shell = {self.object_shell} is a mass fraction; use 0 (solid "
                           "plate) .. 1 (thin-walled shell)")
        if self.steer_trim_sd > 0.1:
            raise BadInput(f"[hil.physics] steer_trim_sd = {self.steer_trim_sd} rad is a servo trim error; use "
                           "0..0.1 (a degree or two, e.g. 0.02)")
        for name in ("floor_mu_run_sd", "floor_mu_body_sd", "drive_speed_sd", "grip_run_sd", "contact_mu_run_sd"):
            if getattr(self, name) > 0.3:
                raise BadInput(f"[hil.physics] {name} = {getattr(self, name)} is a relative spread; use 0..0.3 "
                               "(a few per cent, e.g. 0.05)")
        if self.iterations < 1:
            raise BadInput("[hil.physics] iterations must be >= 1")
        return self

    @classmethod
    def from_table(cls, table: dict[str, Any] | None, base: PhysicsParams | None = None) -> PhysicsParams:
        """Override `base` from a TOML table such as the scenario's `[hil.physics]`.

        Without `base` the table starts from its `profile` (default DEFAULT_PROFILE): the preset's values
        over the field defaults, then the table's own keys over those."""
        if table is not None and not isinstance(table, dict):
            raise BadInput("[hil.physics] must be a table of parameter = value")
        table = dict(table or {})
        name = table.pop("profile", None)
        if name is not None and not isinstance(name, str):
            raise BadInput(f"[hil.physics] profile must be a name ({', '.join(PROFILES)}), got {name!r}")
        if base is None or name is not None:
            name = name or DEFAULT_PROFILE
            if name not in PROFILES:
                raise BadInput(f"[hil.physics] profile = {name!r} is not known; use one of {', '.join(PROFILES)}")
            base = replace(base or cls(), profile=name, **PROFILES[name])
        if not table:
            return base.validate()
        known = {f.name: f for f in fields(cls) if f.name != "profile"}
        kw: dict[str, Any] = {}
        for k, v in table.items():
            if k not in known:
                raise BadInput(f"[hil.physics] unknown parameter {k!r}; known: {', '.join(sorted(known))}")
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise BadInput(f"[hil.physics] {k} must be a number, got {v!r}")
            kw[k] = int(v) if known[k].type in ("int", int) else float(v)
        return replace(base, **kw).validate()


# Named presets of the run-to-run variation (`[hil.physics] profile = NAME`; every other key of the table
# still overrides its preset value). `ideal`: no variation beyond the seeded start (random tail bend, the
# scramble) and the sensor noise, for tests that need exact, repeatable values. `lab`: the causes a real RC
# car and floor add (calibration/README.md "Lab-like variability": each source's reason and its measured
# effect on the spread, against Kim 2017 §3.3.4).
PROFILES: dict[str, dict[str, float]] = {
    "ideal": {"floor_mu_run_sd": 0.0, "floor_mu_body_sd": 0.0, "drive_speed_sd": 0.0, "grip_run_sd": 0.0,
              "contact_mu_run_sd": 0.0, "steer_trim_sd": 0.0},
    "lab": {"floor_mu_run_sd": 0.05, "floor_mu_body_sd": 0.10, "drive_speed_sd": 0.015, "grip_run_sd": 0.025,
            "contact_mu_run_sd": 0.10, "steer_trim_sd": 0.02},
}
DEFAULT_PROFILE = "lab"        # what a scenario without `profile` gets

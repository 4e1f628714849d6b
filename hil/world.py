"""Top-down pymunk world of the HIL harness: cars with chain tails, objects, walls, magnets, hooks.

Design (why):
- No gravity; floor friction is emulated per dynamic body by a pivot joint and a gear joint to the
  static body with max_bias 0 and max_force μ·m·g (gear: μ·m·g·radius of gyration). Such a joint is
  a Coulomb friction: it holds the body still until the applied force exceeds the limit, then it
  slides with that force opposing it. This gives the stick/slip transitions the dissertation's
  primitives rely on (the tail's free side staying put while the other side slides, §3.3.2).
  μ may vary per run and per body (PhysicsParams.floor_mu_*, seeded: real floors are not uniform); an
  object's inertia and torque arm follow PhysicsParams.object_shell (light objects are partly hollow).
- A car is a force-limited velocity servo: a kinematic "control" body moves with the bicycle model
  (speed along the heading, yaw rate v·tan δ / wheelbase) and drags the car body through a pivot +
  gear joint with max_force = min(motor, μ_r·m·g). So the car has no sideways slip at drag speeds
  (the joint also cancels lateral velocity) yet a load bigger than its traction stalls or drags it,
  and the tail's pull acts back on the car. Setting the velocity directly would make the car
  infinitely strong and its tail could never slow it down.
- The tail is a chain of pinned segments. A car never collides with tails (it drives over chains
  on the floor); a tail never collides with itself (chains cross over), but collides with objects,
  walls and other cars' tails (needed for docking: the second tail slides along the first until the
  end magnets meet).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pymunk
import pymunk.autogeometry

from groundstation.errors import BadInput
from groundstation.geometry import wrap
from groundstation.scenario import Object, Robot, Scenario
from hil.params import PhysicsParams

CAT_CAR, CAT_TAIL, CAT_OBJECT, CAT_WALL = 1, 2, 4, 8
CT_TAIL = 1     # pymunk collision_type of chain links (tail-tail friction is set per contact)
# The control bodies' velocity setters, called directly: the substep sets them 500 times a simulated
# second, and assignment through pymunk's typing __setattr__ wrapper was a third of its Python time.
_SET_VELOCITY = pymunk.Body.velocity.fset
_SET_ANGULAR_VELOCITY = pymunk.Body.angular_velocity.fset
HALL_FREE, HALL_HOOKED, HALL_DOCKED = 0, 1, 2


def shape_vertices(shape: str, size: float) -> list[list[tuple[float, float]]]:
    """Convex pieces (body frame) of an object's outline; size is the circumradius."""
    if shape == "square":
        return [[(size * math.cos(a), size * math.sin(a)) for a in (np.arange(4) * math.pi / 2 + math.pi / 4)]]
    if shape == "triangle":
        return [[(size * math.cos(a), size * math.sin(a)) for a in (np.arange(3) * 2 * math.pi / 3)]]
    if shape == "star":
        inner = size * 0.5
        outer_a = np.arange(5) * 2 * math.pi / 5 + math.pi / 2
        inner_a = outer_a + math.pi / 5
        pent = [(inner * math.cos(a), inner * math.sin(a)) for a in inner_a]
        pieces = [pent]
        for k in range(5):
            tip = (size * math.cos(outer_a[k]), size * math.sin(outer_a[k]))
            pieces.append([pent[k - 1], tip, pent[k]])
        return pieces
    raise BadInput(f"unknown object shape {shape!r}; use cylinder, square, triangle or star")


def outline(shape: str, size: float, n: int = 96) -> np.ndarray:
    """Closed outline (k, 2) of an object's footprint, body frame, first point not repeated."""
    if shape == "cylinder":
        a = np.arange(n) * 2 * math.pi / n
        return np.column_stack([size * np.cos(a), size * np.sin(a)])
    if shape == "star":
        a = np.arange(10) * math.pi / 5 + math.pi / 2
        rad = np.where(np.arange(10) % 2 == 0, size, size * 0.5)
        return np.column_stack([rad * np.cos(a), rad * np.sin(a)])
    return np.asarray(shape_vertices(shape, size)[0], float)


@functools.lru_cache(maxsize=64)
def wall_radii(shape: str, size: float) -> tuple[float, float]:
    """(mean, RMS) distance from the centre of a thin wall along the object's outline, where a shell's
    mass and floor contact are: its moment of inertia is m·RMS² (the mean is its exact Coulomb torque arm;
    the world uses the radius of gyration for every body, which for a ring is the same)."""
    poly = outline(shape, size)
    nxt = np.roll(poly, -1, axis=0)
    seg = np.linalg.norm(nxt - poly, axis=1)
    t = (np.arange(256) + 0.5) / 256
    pts = (poly[:, None, :] + t[None, :, None] * (nxt - poly)[:, None, :]).reshape(-1, 2)
    w = np.repeat(seg, 256)
    rho = np.linalg.norm(pts, axis=1)
    return float(np.sum(w * rho) / w.sum()), float(math.sqrt(np.sum(w * rho ** 2) / w.sum()))


def _add_floor_friction(space: pymunk.Space, static: pymunk.Body, body: pymunk.Body, mu: float,
                        g: float, rgyr: float) -> tuple[pymunk.Constraint, pymunk.Constraint]:
    """Coulomb floor friction as velocity constraints to the static body (see module doc)."""
    f = mu * body.mass * g
    pj = pymunk.PivotJoint(static, body, (0, 0), (0, 0))
    pj.max_bias = 0
    pj.max_force = f
    gj = pymunk.GearJoint(static, body, 0.0, 1.0)
    gj.max_bias = 0
    gj.max_force = f * rgyr
    space.add(pj, gj)
    return pj, gj


@dataclass
class _Car:
    robot: Robot
    index: int
    body: pymunk.Body
    control: pymunk.Body
    links: list[pymunk.Body]
    link_len: float
    traction: float = 1.0       # N, the drive joint's force limit (tyre grip / motor thrust)
    drive_k: float = 1.0        # this run's wheel speed per commanded speed (battery, ESC gain)
    steer_trim: float = 0.0     # rad, this run's steering servo centre offset
    speed_cmd: float = 0.0
    steer_cmd: float = 0.0
    hook_cmd: int = 0
    v_motor: float = 0.0        # wheel speed, m/s (after ESC lag / accel limit)
    steer: float = 0.0          # actual servo angle, rad
    odo: float = 0.0            # cumulative signed wheel distance, m
    force: float = 0.0          # last drive force, N (for the ESC current)
    hook_joint: pymunk.Constraint | None = None
    hook_force: float = 0.0
    trail: list[tuple[float, float, float]] = field(default_factory=list)


@dataclass
class _Dock:
    a: int
    b: int
    joint: pymunk.Constraint
    force: float = 0.0


class World:
    """The physics world; ids are the scenario's robot and object ids."""

    def __init__(self, scenario: Scenario, seed: int, params: PhysicsParams):
        self.scenario = scenario
        self.params = p = params
        self.rng = np.random.default_rng(seed)
        # floor-friction variation (PhysicsParams.floor_mu_*): its own stream, so it does not shift
        # the sensor-noise draws of self.rng
        self._floor_rng = np.random.default_rng([int(seed) & 0xFFFFFFFFFFFFFFFF, 0xF100])
        self._floor_run = self._floor_draw(p.floor_mu_run_sd)
        # the car's and chain's run-to-run variation (PhysicsParams.drive_speed_sd ...): a stream of its own,
        # always drawn in the same order, so turning one source on or off leaves the others' draws alone
        # (an ablation compares the same runs) and the floor and sensor streams are untouched
        self._var_rng = np.random.default_rng([int(seed) & 0xFFFFFFFFFFFFFFFF, 0xF102])
        self._contact_k = self._var_factor(p.contact_mu_run_sd)
        self.time = 0.0
        self._steps = 0
        self._since_check = 0.0
        self._check_period = 0.004
        sp = self.space = pymunk.Space()
        sp.gravity = (0.0, 0.0)
        sp.damping = 1.0
        sp.iterations = int(p.iterations)
        sp.collision_slop = p.collision_slop
        self._static = sp.static_body
        self.cars: dict[str, _Car] = {}
        self.objects: dict[str, pymunk.Body] = {}
        self.docks: list[_Dock] = []
        self._dock_block: set[tuple[int, int]] = set()
        self._build_walls()
        mu_tt = p.tail_tail_friction

        def tail_tail(arbiter: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
            arbiter.friction = mu_tt          # chain sliding on chain, not the product of surfaces

        sp.on_collision(CT_TAIL, CT_TAIL, pre_solve=tail_tail)
        for i, r in enumerate(scenario.robots):
            self._add_car(i, r)
        for o in scenario.objects:
            self._add_object(o)
        if p.tail_lay_bend > 0:           # PhysicsParams.tail_lay_bend: no chain lies perfectly straight
            lay = np.random.default_rng([int(seed) & 0xFFFFFFFFFFFFFFFF, 0xF103])
            for rid in self.cars:
                self.bend_tail(rid, lay, p.tail_lay_bend)

    # ------------------------------------------------------------------------------------ building

    def _floor_draw(self, sd: float) -> float:
        """One clipped relative deviation (0 when sd is 0, so a uniform floor draws nothing)."""
        if sd <= 0:
            return 0.0
        return sd * float(np.clip(self._floor_rng.standard_normal(), -3.0, 3.0))

    def _var_factor(self, sd: float) -> float:
        """1 + sd·z, z standard normal clipped at ±3 (drawn whatever sd is: see __init__), at least 0.05."""
        z = float(np.clip(self._var_rng.standard_normal(), -3.0, 3.0))
        return max(0.05, 1.0 + sd * z)

    def floor_mu(self, mu: float) -> float:
        """μ of the floor under one more body: μ·(1 + the run's shared deviation + this body's own)."""
        f = 1.0 + self._floor_run + self._floor_draw(self.params.floor_mu_body_sd)
        return mu * max(0.05, f)

    @classmethod
    def from_scenario(cls, scenario: Scenario, seed: int, params: PhysicsParams | None = None) -> World:
        """Params: explicit `params`, else the scenario's `[hil.physics]` table over the defaults."""
        if params is None:
            params = PhysicsParams.from_table(scenario.hil.get("physics") if scenario.hil else None)
        else:
            params = params.validate()
        return cls(scenario, seed, params)

    def _build_walls(self) -> None:
        p, sp = self.params, self.space
        hw, hh = self.scenario.arena.size[0] / 2, self.scenario.arena.size[1] / 2
        flt = pymunk.ShapeFilter(categories=CAT_WALL)
        r = 0.02
        corners = [(-hw - r, -hh - r), (hw + r, -hh - r), (hw + r, hh + r), (-hw - r, hh + r)]
        for k in range(4):
            s = pymunk.Segment(self._static, corners[k], corners[(k + 1) % 4], r)
            s.friction, s.elasticity, s.filter = p.wall_surface_friction, p.wall_elasticity, flt
            sp.add(s)
        for ob in self.scenario.arena.obstacles:
            pts = [tuple(v) for v in ob.polygon]
            pieces = [pts]
            hull = pymunk.autogeometry.to_convex_hull(pts + [pts[0]], 1e-6)
            if len(hull) - 1 != len(pts):   # concave: decompose into convex parts
                poly = pts + [pts[0]]
                if pymunk.autogeometry.is_closed(poly):
                    pieces = [list(c) for c in pymunk.autogeometry.convex_decomposition(poly, 1e-4)]
            for piece in pieces:
                s = pymunk.Poly(self._static, piece)
                s.friction, s.elasticity, s.filter = p.wall_surface_friction, p.wall_elasticity, flt
                sp.add(s)

    def _add_car(self, index: int, r: Robot) -> None:
        p, sp = self.params, self.space
        x, y, th = r.pose
        body = pymunk.Body(r.mass, pymunk.moment_for_box(r.mass, (p.car_length, p.car_width)))
        body.position, body.angle = (x, y), th
        box = pymunk.Poly.create_box(body, (p.car_length, p.car_width), 0.005)
        box.friction, box.elasticity = p.car_surface_friction, 0.2
        box.filter = pymunk.ShapeFilter(group=index + 1, categories=CAT_CAR, mask=CAT_CAR | CAT_OBJECT | CAT_WALL)
        sp.add(body, box)
        control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        control.position, control.angle = body.position, th
        sp.add(control)
        drive_k, grip_k = self._var_factor(p.drive_speed_sd), self._var_factor(p.grip_run_sd)
        trim = p.steer_trim_sd * float(np.clip(self._var_rng.standard_normal(), -3.0, 3.0))
        traction = min(p.motor_force_max, p.mu_robot * grip_k * r.mass * p.g)
        pj = pymunk.PivotJoint(control, body, (0, 0), (0, 0))
        pj.max_bias, pj.max_force = 0, traction
        gj = pymunk.GearJoint(control, body, 0.0, 1.0)
        gj.max_bias, gj.max_force = 0, traction * p.car_width / 2
        sp.add(pj, gj)
        self._drive_joints = getattr(self, "_drive_joints", {})
        self._drive_joints[r.id] = (pj, gj)

        n = r.tail.links
        ll = r.tail.length / n
        lm = r.tail.mass / n
        c, s_ = math.cos(th), math.sin(th)
        back = p.car_length / 2 + p.tail_attach_offset
        start = (x - back * c, y - back * s_)
        links: list[pymunk.Body] = []
        tflt = pymunk.ShapeFilter(group=index + 1, categories=CAT_TAIL, mask=CAT_TAIL | CAT_OBJECT | CAT_WALL)
        prev, prev_anchor = body, (-back, 0.0)
        rg = ll / math.sqrt(12)
        for k in range(n):
            lb = pymunk.Body(lm, pymunk.moment_for_segment(lm, (-ll / 2, 0), (ll / 2, 0), p.tail_radius))
            d = (k + 0.5) * ll
            lb.position = (start[0] - d * c, start[1] - d * s_)
            lb.angle = th + math.pi       # link frame x axis points away from the car
            seg = pymunk.Segment(lb, (-ll / 2, 0), (ll / 2, 0), p.tail_radius)
            seg.friction, seg.elasticity, seg.filter = p.tail_surface_friction * self._contact_k, p.tail_elasticity, tflt
            seg.collision_type = CT_TAIL
            sp.add(lb, seg)
            sp.add(pymunk.PivotJoint(prev, lb, prev_anchor, (-ll / 2, 0)))
            _add_floor_friction(sp, self._static, lb, self.floor_mu(p.mu_tail), p.g, rg)
            links.append(lb)
            prev, prev_anchor = lb, (ll / 2, 0.0)
        self.cars[r.id] = _Car(robot=r, index=index, body=body, control=control, links=links, link_len=ll,
                               traction=traction, drive_k=drive_k, steer_trim=trim)

    def _add_object(self, o: Object) -> None:
        p, sp = self.params, self.space
        body = pymunk.Body()
        body.position, body.angle = o.pose[:2], o.pose[2]
        shapes: list[pymunk.Shape] = []
        if o.shape == "cylinder":
            shapes.append(pymunk.Circle(body, o.size))
        else:
            pieces = shape_vertices(o.shape, o.size)
            shapes.extend(pymunk.Poly(body, v) for v in pieces)
        areas = [s.area for s in shapes]
        flt = pymunk.ShapeFilter(categories=CAT_OBJECT, mask=CAT_CAR | CAT_TAIL | CAT_OBJECT | CAT_WALL)
        for s, a in zip(shapes, areas, strict=True):
            s.mass = o.mass * a / sum(areas)
            s.friction, s.elasticity, s.filter = p.object_surface_friction, p.object_elasticity, flt
        sp.add(body, *shapes)
        # mass on the outline (PhysicsParams.object_shell): the moment of inertia blends the plate's (pymunk's,
        # from the shapes) with the wall's; the floor-friction torque arm is the radius of gyration, as for
        # every body here (module doc; exact for a ring, 6 % above a disc's mean contact radius 2r/3).
        # object_shell 0 is the solid plate, bit for bit the world before the parameter existed.
        if p.object_shell > 0:
            _, wall_rms = wall_radii(o.shape, o.size)
            body.moment = (1 - p.object_shell) * body.moment + p.object_shell * o.mass * wall_rms ** 2
        rg = math.sqrt(body.moment / body.mass)
        mu = p.mu_object if o.mu is None else o.mu           # scenario objects[].mu: its own material
        _add_floor_friction(sp, self._static, body, self.floor_mu(mu), p.g, rg)
        self.objects[o.id] = body

    # ------------------------------------------------------------------------------------ commands

    def _car(self, robot_id: str) -> _Car:
        try:
            return self.cars[robot_id]
        except KeyError:
            raise BadInput(f"unknown robot id {robot_id!r}; known: {', '.join(self.cars) or 'none'}") from None

    def set_command(self, robot_id: str, speed: float, steer: float, hook: int | bool = 0) -> None:
        """Actuator targets from the firmware: speed m/s (< 0 reverse), steer rad (+ left), hook 0/1."""
        car = self._car(robot_id)
        speed, steer = float(speed), float(steer)
        if not (math.isfinite(speed) and math.isfinite(steer)):
            raise BadInput(f"{robot_id}: actuator command must be finite, got speed={speed} steer={steer}")
        p = self.params
        # an open-loop ESC turns the throttle into a wheel speed that depends on the battery (drive_k); a
        # servo with a trim error centres off by steer_trim and reaches its lock on one side only
        car.speed_cmd = max(-p.speed_max, min(p.speed_max, speed)) * car.drive_k
        car.steer_cmd = max(-p.max_steer, min(p.max_steer, max(-p.max_steer, min(p.max_steer, steer)) + car.steer_trim))
        car.hook_cmd = 1 if hook else 0

    # ------------------------------------------------------------------------------------ stepping

    def step(self, dt: float) -> None:
        """Advance `dt` seconds in substeps of at most params.dt."""
        if not dt > 0:
            return
        n = max(1, int(math.ceil(dt / self.params.dt - 1e-9)))
        h = dt / n
        for _ in range(n):
            self._substep(h)

    def _substep(self, h: float) -> None:
        p = self.params
        for car in self.cars.values():
            # ESC/motor: first-order lag towards the target, slew-limited by the acceleration limit
            dv = (car.speed_cmd - car.v_motor) * min(1.0, h / p.motor_tau)
            lim = p.accel_max * h
            car.v_motor += max(-lim, min(lim, dv))
            ds = car.steer_cmd - car.steer
            lim = p.steer_rate * h
            car.steer += max(-lim, min(lim, ds))
            # only the control body's velocities matter: its joints have max_bias 0 (no position
            # correction), so its position may drift from the car without effect
            b = car.body
            th = b.angle
            v = car.v_motor
            cb = car.control
            c, s = math.cos(th), math.sin(th)
            _SET_VELOCITY(cb, (v * c, v * s))
            _SET_ANGULAR_VELOCITY(cb, self._yaw_rate(car, b.velocity.x * c + b.velocity.y * s)
                                  if p.yaw_grip_limit else v * math.tan(car.steer) / p.wheelbase)
            step_odo = v * h
            if p.odo_noise:
                step_odo += abs(step_odo) * p.odo_noise * float(self.rng.standard_normal())
            car.odo += step_odo
        self.space.step(h)
        self.time += h
        self._steps += 1
        self._since_check += h
        # magnets/hooks: the joint-force filter runs every substep, the capture geometry every
        # ~4 ms (an end moves < 1 cm in that time even in a strike; capture distances are 2-3 cm)
        self._filter_forces(h)
        if self._since_check >= self._check_period - 1e-12:
            self._since_check = 0.0
            ends = {rid: self._end_point(car) for rid, car in self.cars.items()}
            self._update_magnets(ends)
            self._update_hooks(ends)
        if self._steps % 20 == 0:
            for car in self.cars.values():
                car.trail.append((self.time, car.body.position.x, car.body.position.y))

    def _yaw_rate(self, car: _Car, u: float) -> float:
        """Bicycle yaw rate u·tan δ / wheelbase from the car's speed over the ground `u` (not the wheel
        speed: spinning wheels do not turn the car faster), capped where the tyres' lateral grip
        (the drive joint's force limit) cannot hold the curve, u·ω ≤ F/m: the car then understeers
        onto a wider circle, as a real car at its grip limit does.

        Why (calibration/README.md "Strike circle"): yawing at the wheel-speed rate while the drive
        joint could only pull 4 N spun the car on a 0.14 m circle at 0.9 m/s in a 1.5 m/s strike, so the
        car body (not the tail) hit the object."""
        w = u * math.tan(car.steer) / self.params.wheelbase
        cap = car.traction / car.robot.mass / max(abs(u), 1e-3)
        return max(-cap, min(cap, w))

    def _end_point(self, car: _Car) -> pymunk.Vec2d:
        lb = car.links[-1]
        return lb.local_to_world((car.link_len / 2, 0))

    def _filter_forces(self, h: float) -> None:
        p = self.params
        if not self.docks:
            return
        a_f = min(1.0, h / p.force_filter_tau) if p.force_filter_tau > 0 else 1.0
        for d in list(self.docks):
            d.force += (d.joint.impulse / h - d.force) * a_f
            if d.force > p.magnet_break_force:
                self.space.remove(d.joint)
                self.docks.remove(d)
                self._dock_block.add((d.a, d.b))

    def _update_magnets(self, ends: dict[str, pymunk.Vec2d]) -> None:
        p = self.params
        cars = list(self.cars.values())
        if len(cars) < 2:
            return
        docked = {d.a for d in self.docks} | {d.b for d in self.docks}
        for i in range(len(cars)):
            for j in range(i + 1, len(cars)):
                ci, cj = cars[i], cars[j]
                if ci.hook_joint is not None or cj.hook_joint is not None:
                    continue
                ei, ej = ends[ci.robot.id], ends[cj.robot.id]
                dist = (ei - ej).length
                key = (ci.index, cj.index)
                if key in self._dock_block:
                    if dist > p.magnet_rearm:
                        self._dock_block.discard(key)
                    continue
                if ci.index in docked or cj.index in docked or dist > p.magnet_capture:
                    continue
                li, lj = ci.links[-1], cj.links[-1]
                # a magnet pulls but does not push: a slide joint only acts when stretched, so its
                # impulse is the tension the break test needs (compression is taken by contact)
                half = ci.link_len / 2
                joint = pymunk.SlideJoint(li, lj, (half, 0), (cj.link_len / 2, 0), 0.0, p.magnet_gap)
                joint.collide_bodies = False
                self.space.add(joint)
                self.docks.append(_Dock(ci.index, cj.index, joint))
                docked |= {ci.index, cj.index}

    def _update_hooks(self, ends: dict[str, pymunk.Vec2d]) -> None:
        p = self.params
        docked = {d.a for d in self.docks} | {d.b for d in self.docks}
        for car in self.cars.values():
            if car.hook_joint is not None:
                if not car.hook_cmd and car.v_motor < -0.02:
                    self.space.remove(car.hook_joint)
                    car.hook_joint = None
                continue
            if not car.hook_cmd or car.index in docked:
                continue
            end = ends[car.robot.id]
            n = len(car.links) - p.hook_skip_links
            best, best_d = None, p.hook_capture + p.tail_radius
            for lb in car.links[:max(0, n)]:
                q = lb.world_to_local(end)
                half = car.link_len / 2
                qx = max(-half, min(half, q.x))
                dd = math.hypot(q.x - qx, q.y)
                if dd < best_d:
                    best, best_d = (lb, qx), dd
            if best is not None:
                lb, qx = best
                end_link = car.links[-1]
                joint = pymunk.PivotJoint(end_link, lb, (car.link_len / 2, 0), (qx, 0))
                self.space.add(joint)
                car.hook_joint = joint

    # ------------------------------------------------------------------------------------ reading

    def sensors(self, robot_id: str) -> dict[str, Any]:
        """What the car's own hardware measures: odometry, yaw rate, hall (magnet/hook), ESC."""
        car = self._car(robot_id)
        p = self.params
        gyro = car.body.angular_velocity
        if p.gyro_noise:
            gyro += p.gyro_noise * float(self.rng.standard_normal())
        pj = self._drive_joints[robot_id][0]
        force = pj.impulse / self.params.dt
        amps = p.amps_idle + p.amps_per_newton * force
        return {
            "odo": car.odo,
            "gyro": gyro,
            "hall": self.hall(robot_id),
            "esc": {"rpm": car.v_motor * p.rpm_per_mps, "volts": p.battery_volts - p.battery_sag * amps,
                    "amps": amps},
        }

    def hall(self, robot_id: str) -> int:
        car = self._car(robot_id)
        if any(car.index in (d.a, d.b) for d in self.docks):
            return HALL_DOCKED
        return HALL_HOOKED if car.hook_joint is not None else HALL_FREE

    def bend_tail(self, rid: str, rng: Any, sigma: float) -> None:
        """Lay a car's chain as a random walk from its pin (the world builds it straight behind the car):
        the random initial tail configurations of calibration runs (Kim 2017 §3.3.4)."""
        car = self.cars[rid]
        p = self.params
        pin = car.body.local_to_world((-(p.car_length / 2 + p.tail_attach_offset), 0))
        a = car.body.angle + math.pi
        x, y = pin
        ll = car.link_len
        for lb in car.links:
            a += rng.normal(0, sigma)
            lb.position = (x + ll / 2 * math.cos(a), y + ll / 2 * math.sin(a))
            lb.angle = a
            lb.velocity, lb.angular_velocity = (0, 0), 0
            x, y = x + ll * math.cos(a), y + ll * math.sin(a)

    def poses(self) -> dict[str, tuple[float, float, float]]:
        """{entity id: (x, y, theta)} for every robot and object (theta wrapped to [-π, π))."""
        out: dict[str, tuple[float, float, float]] = {}
        for rid, car in self.cars.items():
            b = car.body
            out[rid] = (b.position.x, b.position.y, wrap(b.angle))
        for oid, b in self.objects.items():
            out[oid] = (b.position.x, b.position.y, wrap(b.angle))
        return out

    def velocities(self) -> dict[str, tuple[float, float, float]]:
        """{entity id: (vx, vy, omega)}, e.g. for 'object stopped' checks in tests."""
        out: dict[str, tuple[float, float, float]] = {}
        for rid, car in self.cars.items():
            b = car.body
            out[rid] = (b.velocity.x, b.velocity.y, b.angular_velocity)
        for oid, b in self.objects.items():
            out[oid] = (b.velocity.x, b.velocity.y, b.angular_velocity)
        return out

    def object_angle(self, object_id: str) -> float:
        """Unwrapped object rotation (the dissertation's U1 turns the object by ≈ 4.9 rad)."""
        return self.objects[object_id].angle

    def chain(self, robot_id: str) -> list[tuple[float, float]]:
        """Tail polyline from the pin at the car's rear to the end magnet (links + 1 points)."""
        car = self._car(robot_id)
        half = car.link_len / 2
        pts = [tuple(car.links[0].local_to_world((-half, 0)))]
        pts.extend(tuple(lb.local_to_world((half, 0))) for lb in car.links)
        return [(float(x), float(y)) for x, y in pts]

    def docked_pairs(self) -> list[tuple[str, str]]:
        ids = list(self.cars)
        return [(ids[d.a], ids[d.b]) for d in self.docks]

    def trail(self, robot_id: str) -> list[tuple[float, float, float]]:
        """(t, x, y) samples every 20 substeps, for the top-down view."""
        return list(self._car(robot_id).trail)

    def state_digest(self) -> bytes:
        """Exact bytes of every body's state: equal digests mean identical runs (determinism test)."""
        vals = []
        for b in self.space.bodies:
            vals.extend((b.position.x, b.position.y, b.angle, b.velocity.x, b.velocity.y, b.angular_velocity))
        return np.asarray(vals, dtype=np.float64).tobytes()

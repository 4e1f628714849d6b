"""The `world` calibration executor: one U1/U2 run in the physics world with the firmware's executor
imported in-process (no radio, no camera, no MicroPython process): fast, and the fidelity bench's
reference. Lives in hil (it drives the physics world); `calibration.runner.EXECUTOR_TABLE` names it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from calibration.fit import RunRecord
from calibration.runner import ExecutorOptions, executor_primitive, object_override
from groundstation.errors import BadInput

WORLD_PRIMITIVES = ("U1", "U2")


@dataclass(frozen=True)
class WorldExecutor:
    """One U1 or U2 run in the physics world, object at (0, 0, 0), phi = 0 (Figure 3.4).

    The robot motion is the one `tailbot sim` drives (one source of truth): the planner's
    `groundstation.planning.motion.describe` for the model's primitive (its measured rotation sense,
    phi = 0), compiled by `groundstation.fleet.scripts.compile_robot_motion` from a start 0.6 m
    behind the approach pose, executed segment by segment by firmware/executor.py (imported
    in-process, ticked at 100 Hz with 10 Hz truth pose fixes and the object's 'stopped' flag).
    After the script the car stops and the run ends when the object is at rest.
    Each seed randomises the initial tail configuration (a random-walk bend of every link, Kim 2017
    §3.3.4 "random initial configurations") and the start pose by a few cm / degrees. The recorded
    rotation is the world's continuous, counter-clockwise positive object angle (the fit signs it
    with `rotation`, the model primitive's sense, for the model file). A run whose
    script fails, whose object leaves the arena or never stops is recorded as failed.
    """

    primitive: str
    robot: Any                  # groundstation.scenario.Robot (tail length/mass/links, mass)
    obj: Any                    # groundstation.scenario.Object (shape, size, mass)
    physics: Any                # hil.params.PhysicsParams
    model: str = "paper"        # model file whose geometry/speed the planner compiles
    tail_bend: float = 0.12     # rad, std of the per-link random bend of the initial tail
    pose_noise: tuple[float, float] = (0.02, 0.08)   # m, rad
    lead_in: float = 0.6        # m of straight u- before the approach pose
    timeout_s: float = 40.0
    settle_s: float = 4.0
    fix_delay: float = 0.0      # s: age of the pose fixes the car gets (tracking + radio latency)
    rotation: str = "cw"        # the model primitive's measured sense (what the fit signs theta with)

    def __call__(self, run_index: int, seed: int) -> RunRecord:
        from dataclasses import replace as dc_replace

        from groundstation.fleet.scripts import CarLimits, compile_robot_motion
        from groundstation.planning.models import load_model
        from groundstation.planning.motion import describe
        from groundstation.scenario import Arena, Scenario, Task
        from hil.inproc import InProcessCar
        from hil.world import World

        rng = np.random.default_rng(seed)
        model = load_model(self.model, tail_length=self.robot.tail.length, object_radius=self.obj.size)
        prim = model.primitive(self.primitive)
        rm = describe(prim, (0.0, 0.0, 0.0), 0.0, prim.measured_sense, 0.0, model)
        ax, ay, ah = rm.approach_pose
        en, an = self.pose_noise
        start = (ax - self.lead_in * math.cos(ah) + rng.normal(0, en), ay - self.lead_in * math.sin(ah)
                 + rng.normal(0, en), ah + rng.normal(0, an))
        robot = dc_replace(self.robot, id="r", pose=start)
        obj = dc_replace(self.obj, id="o", pose=(0.0, 0.0, 0.0))
        half = 4.0
        sc = Scenario(name="calibration", arena=Arena(size=(2 * half, 2 * half)), robots=(robot,), objects=(obj,),
                      goals=(), task=Task(kind="single"))
        w = World.from_scenario(sc, seed, self.physics)
        w.bend_tail("r", rng, self.tail_bend)
        comp = compile_robot_motion(rm, start, 1, CarLimits(turning_radius=model.robot.turning_radius))
        car = InProcessCar(w, "r", target="o", fix_delay=self.fix_delay)
        res = car.run(comp.script, max_time=self.timeout_s)
        if res.state != "done":
            return RunRecord(run_index, seed, None, ok=False, duration_s=round(car.now, 3),
                             reason=f"script {res.state} at segment {res.segment} (fault {res.fault})")
        t_stop = car.now + self.settle_s
        while car.now < t_stop:
            car.tick()
            vx, vy, om = w.velocities()["o"]
            if math.hypot(vx, vy) < 0.005 and abs(om) < 0.02 and math.hypot(*w.velocities()["r"][:2]) < 0.01:
                break
        ps = w.poses()
        ox, oy, _ = ps["o"]
        if not all(map(math.isfinite, (ox, oy))) or max(abs(ox), abs(oy)) > half - 0.1:
            return RunRecord(run_index, seed, None, ok=False, reason="tracking failure: object lost")
        if math.hypot(ox, oy) < 0.01:
            return RunRecord(run_index, seed, None, ok=False, reason="object never moved", duration_s=round(car.now, 3))
        rx, ry, rth = ps["r"]
        disp = (ox * 100, oy * 100, float(w.object_angle("o")))
        rel = (rx * 100 - ox * 100, ry * 100 - oy * 100, float(rth))
        return RunRecord(run_index, seed, disp, rel, duration_s=round(car.now, 3))


def world_factory(opts: ExecutorOptions) -> WorldExecutor:
    from groundstation.scenario import load_scenario
    from hil.params import PhysicsParams

    if opts.primitive not in WORLD_PRIMITIVES:
        raise BadInput(f"the world executor runs {', '.join(WORLD_PRIMITIVES)}, not {opts.primitive}; "
                       f"use --executor model or the HIL executor")
    sc = load_scenario(opts.scenario or None)
    if not sc.robots or not sc.objects:
        raise BadInput(f"scenario {sc.name}: calibration needs one robot and one object to copy (tail, shape, mass)")
    physics = PhysicsParams.from_table(sc.hil.get("physics") if sc.hil else None)
    if opts.params.get("physics"):               # `tailbot calibrate identify --param physics.NAME`
        physics = PhysicsParams.from_table(dict(opts.params["physics"]), base=physics)
    kw: dict[str, Any] = {k: float(v) for k, v in opts.params.items() if k in ("tail_bend", "lead_in", "fix_delay")}
    obj = object_override(sc.objects[0], opts.params.get("shape"), opts.params.get("mass"), opts.params.get("mu"))
    model = opts.model or "paper"
    rotation = "cw" if executor_primitive(opts, sc.robots[0].tail.length, obj.size).measured_sense < 0 else "ccw"
    return WorldExecutor(opts.primitive, sc.robots[0], obj, physics, model=model, rotation=rotation, **kw)

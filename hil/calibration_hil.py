"""The `hil` calibration executor: each run is one fresh lockstep HIL simulation of the real loop.

Why: the `world` executor measures the primitive on truth poses with the firmware's executor
imported in-process; this one measures what a lab would: the firmware under MicroPython behind the
simulated radio (a pty opened by pymavlink through CarLink), the virtual camera and the Tracker
(or physics truth with camera=False), the Dubins u- from a random start, a randomly bent tail and
a seeded scramble drive, all driven by `calibration.loop.CalibrationExecutive`. The scenario is
generated per run from `--sim SCENARIO`'s first robot and object (arena, floor tags, camera and
[hil] tables kept; obstacles, goals and faults dropped): object at the arena centre, car at a
seeded random pose. Named `hil` in `calibration.runner.EXECUTOR_TABLE` (the `--sim` default).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from calibration.fit import RunRecord
from calibration.loop import CalibrationExecutive, LoopConfig, primitive_frame
from calibration.runner import ExecutorOptions, executor_primitive
from groundstation.errors import BadInput


@dataclass(frozen=True)
class HilExecutor:
    """One calibration run = one deterministic HIL simulation (picklable: process pools and dask work)."""

    primitive: str
    base: Any                          # groundstation.scenario.Scenario: arena, markers, camera, [hil]
    robot: Any                         # its first robot (tail, tag)
    obj: Any                           # its first object, --shape/--mass applied
    model: str = "paper"
    camera: bool = True                # virtual camera + Tracker; False: physics truth poses
    python: str = "micropython"        # firmware interpreter (cpython allowed)
    camera_hz: float = 10.0
    cycle: float = 0.02                # ground-station cycle, s of sim time (as `tailbot sim`)
    tail_bend: float = 0.12            # rad, std of the per-link random bend of the initial chain
    car_distance: tuple[float, float] = (0.9, 1.4)   # m from the object to the car's random start
    scramble: bool = True
    max_time: float = 150.0            # sim seconds per run
    rotation: str = "cw"               # the model primitive's measured sense (the fit signs theta)
    u0_d_cm: tuple[float, ...] = LoopConfig.u0_d_cm   # U0: planned travels d, cycled by run index

    def scenario(self, rng: np.random.Generator) -> Any:
        """The run's one-car-one-object scenario: object at the centre, car at a random pose."""
        from groundstation.scenario import Arena, Task

        b, d, h = rng.uniform(-math.pi, math.pi), rng.uniform(*self.car_distance), rng.uniform(-math.pi, math.pi)
        robot = replace(self.robot, pose=(d * math.cos(b), d * math.sin(b), h))
        obj = replace(self.obj, pose=(0.0, 0.0, float(rng.uniform(-math.pi, math.pi))))
        hil = {k: v for k, v in (self.base.hil or {}).items() if k != "faults"}
        return replace(self.base, name=f"calibrate-{self.primitive}", arena=Arena(size=self.base.arena.size),
                       robots=(robot,), objects=(obj,), goals=(), task=Task(kind="single", object=obj.id), hil=hil)

    def __call__(self, run_index: int, seed: int) -> RunRecord:
        from groundstation.fleet.dispatch import ScriptIds
        from groundstation.fleet.link import CarLink
        from groundstation.fleet.loop import Fleet
        from groundstation.planning.models import load_model
        from groundstation.runtime import GuardConfig, Guards, Runtime
        from groundstation.runtime import LoopConfig as RuntimeConfig
        from hil.backends import LockstepClock, pose_source
        from hil.inproc import loop_pose_lag, provision_firmware_params
        from hil.orchestrator import Orchestrator

        wall0 = time.perf_counter()
        rng = np.random.default_rng(seed)
        sc = self.scenario(rng)
        rid, oid = sc.robots[0].id, sc.objects[0].id
        model = load_model(self.model, tail_length=self.robot.tail.length, object_radius=self.obj.size)
        orch = Orchestrator(sc, seed, python=self.python, camera=self.camera, camera_hz=self.camera_hz)
        provision_firmware_params(orch, loop_pose_lag(orch, self.cycle))
        orch.world.bend_tail(rid, rng, self.tail_bend)
        truth: dict[str, Any] = {}

        def event(t: float, kind: str, **kw: Any) -> None:
            if kind == "dispatch" and kw.get("primitive") == self.primitive:
                truth["obj0"], truth["angle0"] = orch.world.poses()[oid], orch.world.object_angle(oid)

        fleet = None
        try:
            orch.start()
            link = CarLink.open(rid, orch.pty_path(rid), sysid=orch.sysid(rid))
            fleet = Fleet({rid: link})
            cfg = LoopConfig(scramble=self.scramble, object_timeout=10.0, u0_d_cm=self.u0_d_cm)
            execu = CalibrationExecutive(sc, fleet, self.primitive, model, ids=ScriptIds(1), config=cfg, event=event)
            execu.start_run(run_index, seed, 0.0)
            guards = Guards([rid], GuardConfig(max_time=self.max_time, budget_label="simulated-time"))
            runtime = Runtime(fleet, execu, LockstepClock(orch), pose_source(sc, orch, self.camera), guards,
                              config=RuntimeConfig(cycle=self.cycle, progress_every=0.0))
            end = runtime.run()
            rec = execu.finished
            if rec is None or execu.fatal is not None:
                why = execu.fatal or end.reason
                if end.kind == "budget":
                    why = f"{why} (state {execu.state})"
                rec = RunRecord(run_index, seed, None, ok=False, reason=why)
            extra = dict(rec.extra)
            if rec.ok and "obj0" in truth:        # what physics says, to judge the tracked measurement
                w = orch.world.poses()
                td, tr = primitive_frame(truth["obj0"], float(extra["phi"]), w[oid], w[rid],
                                         orch.world.object_angle(oid) - truth["angle0"])
                extra["truth_displacement"] = [round(v, 4) for v in td]
                extra["truth_robot_end"] = [round(v, 4) for v in tr]
            extra.update(sim_time_s=round(orch.clock.now(), 3), wall_time_s=round(time.perf_counter() - wall0, 3),
                         camera=self.camera, python=self.python)
            return replace(rec, extra=extra)
        finally:
            if fleet is not None:
                fleet.close()
            orch.close()


def hil_factory(opts: ExecutorOptions) -> HilExecutor:
    from calibration.runner import object_override
    from groundstation.scenario import load_scenario

    sc = load_scenario(opts.scenario or None)
    if not sc.robots or not sc.objects:
        raise BadInput(f"scenario {sc.name}: calibration needs one robot and one object to copy (tail, shape, mass)")
    obj = object_override(sc.objects[0], opts.params.get("shape"), opts.params.get("mass"), opts.params.get("mu"))
    model = opts.model or "paper"
    prim = executor_primitive(opts, sc.robots[0].tail.length, obj.size)
    kw: dict[str, Any] = {}
    if "camera" in opts.params:
        kw["camera"] = bool(opts.params["camera"])
    if "python" in opts.params:
        kw["python"] = str(opts.params["python"])
    for k in ("tail_bend", "max_time", "camera_hz"):
        if k in opts.params:
            kw[k] = float(opts.params[k])
    if "scramble" in opts.params:
        kw["scramble"] = bool(opts.params["scramble"])
    if "u0_d_cm" in opts.params:
        kw["u0_d_cm"] = tuple(float(v) for v in opts.params["u0_d_cm"])
    return HilExecutor(opts.primitive, sc, sc.robots[0], obj, model=model,
                       rotation="cw" if prim.measured_sense < 0 else "ccw", **kw)


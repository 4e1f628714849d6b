"""Run a compiled motion script on one World car with the firmware's own executor, in-process.

Why: calibration campaigns and recipe tuning need hundreds of primitive runs; the full HIL loop
(MicroPython process, radio, pty, camera) costs ~10x more wall time. Here the firmware's modules
(firmware/control.py Estimator/Output, firmware/executor.py Executor) are imported into this
process and ticked at the firmware rate against `hil.world.World`, fed with world sensors and
truth pose fixes like the ground station sends them. So the robot motion of a primitive has one
source of truth: planner `describe` -> fleet `compile_robot_motion` -> firmware executor.
"""

from __future__ import annotations

import importlib.util
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from groundstation.geometry import RestDetector
from hil.params import PhysicsParams
from protocol import script as S

FIRMWARE_DIR = Path(__file__).resolve().parent.parent / "firmware"
_FW: dict[str, ModuleType] = {}


def firmware_modules() -> dict[str, ModuleType]:
    """firmware/{control,params,executor}.py loaded under private names (they import each other flat)."""
    if _FW:
        return _FW
    saved = {k: sys.modules.get(k) for k in ("control", "params", "executor")}
    try:
        for name in ("control", "params", "executor"):
            spec = importlib.util.spec_from_file_location(name, FIRMWARE_DIR / f"{name}.py")
            assert spec is not None and spec.loader is not None
            mod = importlib.util.module_from_spec(spec)
            sys.modules[name] = mod          # executor.py does `from control import ...`
            spec.loader.exec_module(mod)
            _FW[name] = mod
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    return _FW


def firmware_param_values(physics: PhysicsParams, pose_lag: float = 0.0) -> dict[str, float]:
    """Firmware parameters that must match the simulated car and rig (steering lock, wheelbase, fix age).

    A real car is set up the same way (`tailbot params set STEER_MAX ...`): the executor's STRIKE
    steers at STEER_MAX, so a lock smaller than the car's would strike on a wider circle; and a
    strike's run-up ends where the car *thinks* it is, so stale fixes (POSE_LAG) shift the circle.
    """
    return {"STEER_MAX": round(physics.max_steer, 4), "WHEELBASE": round(physics.wheelbase, 4),
            "POSE_LAG": round(min(max(pose_lag, 0.0), 0.5), 4)}


class _Store:
    def load(self, name: str) -> Any:
        return None

    def save(self, name: str, data: Any) -> None:
        return None


@dataclass(frozen=True)
class ScriptResult:
    state: str                 # done | failed | aborted | timeout
    fault: int
    segment: int               # last segment index (1-based)
    time: float                # sim seconds spent


class InProcessCar:
    """One World car driven by the firmware executor (CPython import of the MicroPython sources)."""

    def __init__(self, world: Any, robot_id: str, target: str | None = None, *, tick_hz: float = 100.0,
                 fix_hz: float = 10.0, params: dict[str, float] | None = None, fix_delay: float = 0.0) -> None:
        fw = firmware_modules()
        self.w, self.rid, self.target = world, robot_id, target
        self.params = fw["params"].Params(None)
        values = {**firmware_param_values(world.params, fix_delay), **(params or {})}
        for k, v in values.items():
            err = self.params.set(k, v, persist=False)
            if err:
                raise ValueError(err)
        ctl = fw["control"]
        self.est, self.obj, self.partner, self.out = ctl.Estimator(), ctl.Track(), ctl.Track(), ctl.Output()
        self.ex = fw["executor"].Executor(self.params, self.est, self.obj, self.partner, 1,
                                          fw["executor"].Journal(_Store()))
        self.fw = fw
        self.dt = 1.0 / tick_hz
        self.fix_every = max(1, round(tick_hz / fix_hz))
        self.now = 0.0
        self._ticks = 0
        self._rest = RestDetector()     # the ground station's 'object stopped' (speed 2 cm/s over 0.5 s)
        self.fix_delay = fix_delay      # s: age of the pose fixes (camera + tracking + radio latency)
        self._hist: list[tuple[float, tuple[float, float, float]]] = []

    def _feed(self) -> None:
        """Pose fixes (own pose, target object with the 'stopped' flag) as the ground station sends them."""
        poses = self.w.poses()
        x, y, th = poses[self.rid]
        if self.fix_delay > 0:
            self._hist.append((self.now, (x, y, th)))
            while len(self._hist) > 1 and self._hist[1][0] <= self.now - self.fix_delay:
                self._hist.pop(0)
            x, y, th = self._hist[0][1]
        self.est.fix(self.now, x, y, th, self.params.get("POSE_BLEND"), self.params.get("POSE_LAG"))
        if self.target is not None:
            ox, oy, oth = poses[self.target]
            vx, vy, _ = self.w.velocities()[self.target]
            stopped = self._rest.update(self.now, {self.target: (ox, oy, oth)})[self.target]
            self.obj.set(self.now, ox, oy, oth, vx, vy, 1 | (2 if stopped else 0))

    def run(self, script: S.Script, max_time: float = 120.0) -> ScriptResult:
        """Load, start and tick until the script ends (then stop the car); returns how it ended."""
        ex = self.ex
        err = ex.load(script)
        if err:
            raise ValueError(err)
        self._feed()
        ok, _, reason = ex.start(script.script_id, self.now)
        if not ok:
            raise ValueError(reason)
        t_end = self.now + max_time
        sensors = self.w.sensors(self.rid)
        self.est.update(self.now, sensors["odo"], sensors["gyro"])
        while ex.state == self.fw["executor"].RUNNING and self.now < t_end:
            self.tick()
        state = {self.fw["executor"].DONE: "done", self.fw["executor"].FAILED: "failed",
                 self.fw["executor"].ABORTED: "aborted"}.get(ex.state, "timeout")
        if state == "timeout":
            ex.abort(self.fw["executor"].ABORTED, 0)
        return ScriptResult(state, int(ex.reason), ex.index + 1, self.now)

    def tick(self) -> None:
        """One firmware tick (sensors -> executor -> output shaping -> actuators), then physics."""
        s = self.w.sensors(self.rid)
        self.est.update(self.now, s["odo"], s["gyro"])
        if self._ticks % self.fix_every == 0:
            self._feed()
        elif self.fix_delay > 0:
            self._hist.append((self.now, self.w.poses()[self.rid]))
        self.ex.step(self.now, s["odo"], s["hall"])
        p = self.params
        self.out.command(self.ex.cmd_speed, self.ex.cmd_steer, self.dt, p.get("SPD_MAX"), p.get("SPD_ACCEL"),
                         p.get("STEER_MAX"), p.get("STEER_RATE"))
        self.w.set_command(self.rid, self.out.speed, self.out.steer, self.ex.cmd_hook)
        self.w.step(self.dt)
        self.now += self.dt
        self._ticks += 1

    def idle(self, seconds: float) -> None:
        """Stop the car (output slews down) and let the world settle for `seconds`."""
        end = self.now + seconds
        while self.now < end - 1e-9:
            self.tick()


def provision_firmware_params(orch: Any, pose_lag: float = 0.0) -> None:
    """Write `firmware_param_values` into every car's params.json before the firmware boots.

    Why: firmware/params.py ships STEER_MAX = 0.45 rad while the simulated car locks at
    PhysicsParams.max_steer (0.60 rad); without this a STRIKE circles at 0.33 m instead of 0.23 m.
    """
    import json

    values = firmware_param_values(orch.world.params, pose_lag)
    for rid, fw in orch.firmware.items():
        d = Path(getattr(fw, "data_dir", orch.data_dir / rid))
        d.mkdir(parents=True, exist_ok=True)
        f = d / "params.json"
        try:
            cur = json.loads(f.read_text()) if f.exists() else {}
        except ValueError:
            cur = {}
        f.write_text(json.dumps({**(cur if isinstance(cur, dict) else {}), **values}))


def loop_pose_lag(orch: Any, cycle: float) -> float:
    """Mean age (s) of a pose fix when the firmware applies it in the HIL loop.

    The ground station forwards each pose once, in the cycle it reads it (fleet session); then
    radio latency, one TAILBOT_POSE (~48 bytes) on the air and half a firmware tick. The camera path
    adds capture -> delivery (camera_latency) and half a ground-station `cycle` (the wait for the
    cycle that reads the delivered frame).
    """
    age = orch.radio_params.latency + 48 / (orch.radio_params.baud / 10) + 0.005
    if orch.camera_latency is not None:
        # a frame's poses go out in the first ground-station cycle after its delivery
        age += orch.camera_latency + 0.5 * cycle
    return age

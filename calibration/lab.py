"""The `lab` calibration executor: runs one primitive again and again on a real car with the camera.

Why: a lab calibrates on the real floor, tail and objects (Kim 2017 §3.3.4). The loop is
`calibration.loop.CalibrationExecutive` (the same one the `hil` executor drives in simulation), here
on the wall clock with a CarLink per `--link` and the Tracker on `--source`'s frames, as in
`tailbot run`. Runs are sequential on one car over one connection (`serial_only`: the run engine
refuses --jobs > 1 and --scheduler). Between runs the object stays where it came to rest; when it is
outside the working area the operator is asked on stderr to move it back and the run waits.
Ctrl-C sends an emergency stop (as `tailbot run` does) and ends the campaign; recorded runs stay.

    tailbot calibrate primitives --primitive U1 --runs 20 --link r1=/dev/ttyUSB0,57600 --source 0
            --scenario lab.toml --out lab.json
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field, replace
from typing import Any, TextIO

from calibration.fit import RunRecord
from calibration.loop import CalibrationExecutive, LoopConfig
from calibration.runner import CampaignStop, ExecutorOptions, executor_primitive
from groundstation.errors import BadInput, CameraError, LinkError


def open_source(spec: str) -> Any:
    """The camera (a module-level name so tests can substitute a rendered source)."""
    from groundstation.tracking import open_source as _open

    return _open(spec)


@dataclass
class _Rig:
    fleet: Any
    poses: Any                         # groundstation.runtime.CameraPoses
    execu: CalibrationExecutive
    runtime: Any                       # groundstation.runtime.Runtime
    recorder: Any = None


@dataclass(eq=False)
class LabExecutor:
    """`(run_index, seed) -> RunRecord` on the lab's car; connects on the first run, keeps the link open."""

    primitive: str
    scenario: Any                      # groundstation.scenario.Scenario (arena, tags, camera, car, object)
    car: str
    url: str
    source_spec: str
    model: str = "paper"
    rotation: str = "cw"
    key: bytes | None = None
    connect_timeout: float = 15.0
    config: LoopConfig = field(default_factory=LoopConfig)
    backend: str = "aruco"
    stream: TextIO | None = None       # where operator requests go (default stderr)
    record_dir: str | None = None      # the session's run.tlog + events.jsonl (a new or empty folder)
    serial_only: bool = True           # one car, one link: the run engine runs these one at a time
    _rig: _Rig | None = field(default=None, repr=False)
    _asked: str | None = field(default=None, repr=False)
    _last_cycle: float | None = field(default=None, repr=False)
    _slowest: float = field(default=0.0, repr=False)

    def _say(self, msg: str) -> None:
        out = self.stream or sys.stderr
        print(f"tailbot calibrate: {msg}", file=out, flush=True)

    def _open(self) -> _Rig:
        if self._rig is not None:
            return self._rig
        from groundstation.fleet.dispatch import ScriptIds
        from groundstation.fleet.link import CarLink
        from groundstation.fleet.loop import Fleet
        from groundstation.planning.models import load_model
        from groundstation.runtime import CameraPoses, GuardConfig, Guards, LoopConfig, Runtime, WallClock
        from groundstation.runtime.lab import wait_for_cars
        from groundstation.tracking import Tracker

        sc = self.scenario
        robot = sc.robot(self.car)
        obj = sc.objects[0]
        model = load_model(self.model, tail_length=robot.tail.length, object_radius=obj.size)
        try:
            source = open_source(self.source_spec)
        except CameraError as exc:
            raise CampaignStop(f"camera: {exc}") from exc
        rec = None
        if self.record_dir is not None:
            from groundstation.fleet.records import RunRecorder, new_run_dir

            rec = RunRecorder(new_run_dir(self.record_dir))
        clock = WallClock()
        try:
            links = {self.car: CarLink.open(self.car, self.url, sysid=None, key=self.key, recorder=rec)}
            fleet = Fleet(links, recorder=rec)
            wait_for_cars(fleet, {self.car: self.url}, clock.now, self.connect_timeout)
        except LinkError as exc:
            source.close()
            if rec is not None:
                rec.close()
            raise CampaignStop(f"{exc}") from exc
        poses = CameraPoses(source, Tracker(sc, None, backend=self.backend), clock.now)
        # script ids from the clock: the car's exactly-once journal refuses an id it has run before
        ids = ScriptIds(int(time.time()) % (1 << 23) + 1)
        execu = CalibrationExecutive(sc, fleet, self.primitive, model, car=self.car, obj=obj.id, ids=ids,
                                     config=self.config, event=rec.event if rec is not None else None)
        # the car must stay tracked; the object may be out of view while the operator brings it back
        guards = Guards([self.car], GuardConfig(link_lost_after=self.connect_timeout), start=clock.now())
        runtime = Runtime(fleet, execu, clock, poses, guards, log=rec,
                          config=LoopConfig(progress_every=0.0), on_cycle=self._on_cycle)
        self._rig = _Rig(fleet, poses, execu, runtime, rec)
        return self._rig

    def _on_cycle(self, now: float) -> None:
        """The operator's requests (object outside the working area) and the slowest cycle."""
        rig = self._rig
        if rig is None:
            return
        req = rig.execu.request
        if req is not None and req != self._asked:
            self._asked = req
            self._say(req)
        if self._last_cycle is not None:
            self._slowest = max(self._slowest, now - self._last_cycle)
        self._last_cycle = now

    def __call__(self, run_index: int, seed: int) -> RunRecord:
        rig = self._open()
        execu = rig.execu
        execu.start_run(run_index, seed, rig.runtime.clock.now())
        self._asked, self._last_cycle, self._slowest = None, None, 0.0
        end = rig.runtime.run()
        if end.kind == "operator":
            self._say(f"interrupted: emergency stop sent to {self.car}; recorded runs are kept")
            self.close()
            raise KeyboardInterrupt
        rec = execu.finished
        if rec is not None and execu.fatal is None:   # the slowest cycle: above FS_GCS_TIMEOUT the car's failsafe trips
            return replace(rec, extra={**rec.extra, "slowest_cycle_s": round(self._slowest, 3)})
        reason = execu.fatal or end.reason
        if end.kind == "done":                       # the executive gave up: stop the car, as a guard would
            rig.runtime.stop_all(reason, kind="executive")
        self.close()
        raise CampaignStop(f"{reason}; the runs recorded so far are kept, rerun the same command to resume")

    def close(self) -> None:
        rig, self._rig = self._rig, None
        if rig is None:
            return
        try:
            rig.fleet.close()
        finally:
            rig.poses.close()
            if rig.recorder is not None:
                rig.recorder.close()

    def __getstate__(self) -> dict[str, Any]:
        raise TypeError("the lab executor holds one car's live link and cannot be sent to another process")


def _lab_key(signing: dict[str, Any] | None) -> bytes | None:
    """Signed by default, as `tailbot run`: --key-file, else the default key if it exists; --no-sign opts out."""
    from groundstation.runtime.lab import signing_key

    sg = signing or {}
    return signing_key(sg.get("key_file"), bool(sg.get("no_sign")), who="tailbot calibrate primitives")


def lab_factory(opts: ExecutorOptions) -> LabExecutor:
    from groundstation.runtime.lab import parse_links
    from groundstation.scenario import load_scenario

    if not opts.source:
        raise BadInput("lab runs need --source CAMERA (a camera index, video file, image folder or stream URL)")
    if not opts.scenario:
        raise BadInput("lab runs need --scenario FILE: the arena, floor tags, camera, car and object of the lab")
    sc = load_scenario(opts.scenario)
    if len(sc.robots) != 1 or not sc.objects:
        raise BadInput(f"scenario {sc.name}: a lab calibration needs exactly one robot and an object (it has "
                       f"{len(sc.robots)} robot(s), {len(sc.objects)} object(s)); write a one-car scenario")
    if sc.objects[0].tag is None or sc.robots[0].tag is None:
        raise BadInput(f"scenario {sc.name}: the car and the object need tags to be tracked; add tag = {{ id = ... }}")
    urls = parse_links(sc, list(opts.links))
    car, url = next(iter(urls.items()))
    model = opts.model or "paper"
    prim = executor_primitive(opts, sc.robots[0].tail.length, sc.objects[0].size,
                              "the lab executor calibrates the model's primitives (U0, U1, U2, ...)")
    kw: dict[str, Any] = {}
    if "connect_timeout" in opts.params:
        kw["connect_timeout"] = float(opts.params["connect_timeout"])
    if "record" in opts.params:
        kw["record_dir"] = str(opts.params["record"])
    if "object_timeout" in opts.params:
        kw["config"] = LoopConfig(object_timeout=float(opts.params["object_timeout"]))
    if "u0_d_cm" in opts.params:
        base_cfg = kw.get("config", LoopConfig())
        kw["config"] = replace(base_cfg, u0_d_cm=tuple(float(v) for v in opts.params["u0_d_cm"]))
    return LabExecutor(opts.primitive, sc, car, url, opts.source, model=model,
                       rotation="cw" if prim.measured_sense < 0 else "ccw", key=_lab_key(opts.params.get("signing")), **kw)


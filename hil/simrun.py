"""`tailbot sim SCENARIO`: the whole loop in the HIL harness, deterministic for a seed.

firmware (MicroPython, one process per car) <-> simulated radio <-> pty <-> ground station links
(pymavlink, the same code path as a USB radio) ; physics -> virtual camera -> tracking -> executive
(planner + compiler + dispatcher). Time is the orchestrator's simulated clock; the ground station
runs one cycle every `cycle` sim seconds between lockstep steps.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from groundstation.errors import BadInput
from groundstation.executive import TrackingGuard
from groundstation.fleet.link import CarLink
from groundstation.fleet.loop import Fleet
from groundstation.fleet.records import RunRecorder, new_run_dir
from groundstation.mission import goal_errors, plan_summary, prepare, task_success
from groundstation.operator_stop import OperatorStop
from groundstation.scenario import Scenario, load_scenario
from hil.faults import FaultInjector, FaultPlan, plan_from_args, plan_from_table
from hil.inproc import loop_pose_lag, provision_firmware_params
from hil.orchestrator import Orchestrator
from hil.radio import RadioParams

Pose = tuple[float, float, float]


@dataclass(frozen=True)
class SimOptions:
    seed: int | None = None
    out: str | None = None
    python: str = "micropython"
    camera: bool = True
    realtime: bool = False
    max_time: float | None = None     # simulated seconds; default from the task size
    model: str | None = None
    cycle: float = 0.02               # ground-station cycle (s of sim time)
    camera_hz: float = 10.0           # virtual camera rate: render + AprilTag tracking per frame is most of
    #                                   the wall time; 10 Hz = the pose feed rate to the cars (pose_hz)
    progress: bool = True
    nodes: int | None = None
    faults: FaultPlan | None = None   # on top of the scenario's [hil.faults] table
    sign: bool = False                # fresh signing key provisioned into every car before boot
    tracking_stop_after: float = 5.0  # stop-all when a car/object is untracked this long (0 = never)
    heap: str | None = None           # firmware MicroPython heap (e.g. "128k"); None: the board file's


class RestDetector:
    """'Object stopped' from a pose history (used when poses come from physics, not the tracker)."""

    def __init__(self, speed: float = 0.02, dwell: float = 0.5) -> None:
        self.speed, self.dwell = speed, dwell
        self.hist: dict[str, deque[tuple[float, Pose]]] = {}

    def update(self, now: float, poses: dict[str, Pose]) -> dict[str, bool]:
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


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


OPERATOR_EVENTS = {
    "link_lost": "link to {car} lost ({silent_s} s silent): the car's failsafe stops it",
    "link_restored": "link to {car} restored",
    "link_error": "link to {car} failed: {error}",
    "fault": "{car} reported fault code {code} (detail {detail})",
    "script_failed": "{car} script {script_id} ({label}) failed: {reason}",
    "paused": "{car} script {script_id} paused: {reason}",
    "stop_all": "STOP ALL: {reason}",
    "emergency_stop": "emergency stop sent to {car}",
    "primitive_interrupted": "{car} primitive {primitive} interrupted ({why}): re-synchronising, then retrying",
    "step_interrupted": "step {step} interrupted ({cars}): re-synchronising, then redoing it",
    "resynced": "re-synchronised {car}{cars} after {after_s} s: continuing",
}


class _OperatorTee:
    """The run recorder, plus one stderr line for every fault-related event (the operator's view)."""

    def __init__(self, rec: RunRecorder) -> None:
        self.rec = rec

    def packet(self, t: float, raw: bytes) -> None:
        self.rec.packet(t, raw)

    def summary(self, doc: dict[str, Any]) -> None:
        self.rec.summary(doc)

    def event(self, t: float, kind: str, **data: Any) -> None:
        self.rec.event(t, kind, **data)
        fmt = OPERATOR_EVENTS.get(kind)
        if fmt is not None:
            d = {"car": "", "cars": "", **data}
            try:
                _stderr(f"[{t:7.1f} s sim] " + fmt.format(**d))
            except (KeyError, IndexError):
                _stderr(f"[{t:7.1f} s sim] {kind}: {data}")


def _fault_plan(sc: Scenario, seed: int, opts: SimOptions) -> FaultPlan:
    plan = plan_from_table((sc.hil or {}).get("faults"), sc.source, seed)
    if opts.faults is not None:
        plan = plan.merged(opts.faults)
    return replace(plan, seed=seed).check_cars(r.id for r in sc.robots)


def _provision_keys(orch: Orchestrator, key: bytes) -> None:
    """Write the signing key into every car's data dir before it boots (firmware/link.py loads it)."""
    for rid, fw in orch.firmware.items():
        d = Path(getattr(fw, "data_dir", orch.data_dir / rid))
        d.mkdir(parents=True, exist_ok=True)
        kf = d / "signing.key"
        kf.write_bytes(key)
        kf.chmod(0o600)


def _exec_journals(orch: Orchestrator) -> dict[str, dict[str, int]]:
    """Each car's persisted exactly-once journal (script id -> runs), read before the rig is closed."""
    out: dict[str, dict[str, int]] = {}
    for rid, fw in orch.firmware.items():
        path = Path(getattr(fw, "data_dir", orch.data_dir / rid)) / "exec.json"
        try:
            doc = json.loads(path.read_text())
            out[rid] = {str(int(a)): int(b) for a, b in doc.get("runs", [])}
        except (OSError, ValueError, TypeError, AttributeError):
            out[rid] = {}
    return out


def run_scenario(sc: Scenario, opts: SimOptions) -> dict[str, Any]:
    """Run the scenario to the end; returns the CONTRACTS.md `tailbot sim` JSON document."""
    seed = sc.seed if opts.seed is None else opts.seed
    wall0 = time.perf_counter()
    folder = new_run_dir(opts.out, base="runs", label=sc.name)
    plan, make_exec = prepare(sc, seed, model=opts.model, nodes=opts.nodes)
    max_time = opts.max_time or (600.0 if sc.task.kind == "single" else 1200.0)
    faults = _fault_plan(sc, seed, opts)
    radio = faults.radio(RadioParams.from_table((sc.hil or {}).get("radio")))
    with RunRecorder(folder) as rec0:
        rec = _OperatorTee(rec0)
        rec.event(0.0, "plan", scenario=sc.name, seed=seed, plan=plan.to_json())
        if not faults.empty:
            rec.event(0.0, "faults", faults=faults.describe())
            _stderr("tailbot sim: injected faults: " + "; ".join(faults.describe()))
        orch = Orchestrator(sc, seed, python=opts.python, camera=opts.camera, realtime=opts.realtime,
                            radio_params=radio, camera_hz=opts.camera_hz, heap=opts.heap)
        provision_firmware_params(orch, loop_pose_lag(orch, opts.cycle))   # STEER_MAX, POSE_LAG of this rig
        key = None
        if opts.sign:
            import secrets

            key = secrets.token_bytes(32)
            _provision_keys(orch, key)
            rec.event(0.0, "signing", enabled=True)
        fleet = None
        journals: dict[str, dict[str, int]] = {}
        try:
            orch.start()
            injector = FaultInjector(faults, orch, notify=_stderr)
            links = {r.id: CarLink.open(r.id, orch.pty_path(r.id), sysid=orch.sysid(r.id), recorder=rec, key=key)
                     for r in sc.robots}
            fleet = Fleet(links, recorder=rec)
            state = PoseSource(sc, orch, opts.camera, injector)
            execu = make_exec(fleet, {r.id: orch.sysid(r.id) for r in sc.robots},
                              lambda t, kind, **kw: rec.event(t, kind, **kw))
            guard = TrackingGuard([r.id for r in sc.robots] + [o.id for o in sc.objects], opts.tracking_stop_after)
            out = execu.out
            next_report = 0.0
            with OperatorStop() as ctrl_c:
                while not out.done and orch.clock.now() < max_time and not ctrl_c.requested:
                    injector.before_step(orch.clock.now())
                    orch.step_until(orch.clock.now() + opts.cycle)
                    now = orch.clock.now()
                    poses, stopped = state.read(now)
                    fleet.feed_poses(now, poses, stopped, captured=state.captured(now))
                    fleet.poll(now)
                    execu.update(now, poses, stopped)
                    why = guard.check(now, fleet.seen)
                    if why is not None and not out.done:
                        fleet.interrupt(now, why)
                        orch.step_until(now + 0.5)        # let the stop reach the cars
                        fleet.poll(orch.clock.now())
                        execu._finish(orch.clock.now(), False, why)
                    if opts.progress and now >= next_report:
                        next_report = now + 5.0
                        _stderr(f"[{now:7.1f} s sim] {execu.progress_line(poses)}")
                if ctrl_c.requested and not out.done:
                    now = orch.clock.now()
                    fleet.interrupt(now)
                    rec.event(now, "interrupted", reason="operator interrupt (Ctrl-C): every car stopped")
                    orch.step_until(now + 0.5)        # let the stop reach the cars
                    fleet.poll(orch.clock.now())
                    execu._finish(orch.clock.now(), False, "interrupted by the operator")
                elif not out.done:
                    execu._finish(orch.clock.now(), False, f"simulated-time budget of {max_time:.0f} s used up")
            truth = orch.world.poses()
            sim_time = orch.clock.now()
            journals = _exec_journals(orch)
            fault_stats = injector.stats()
            gs_exec = {c: {str(k): v for k, v in link.session.exec_log.items()} for c, link in links.items()}
        finally:
            if fleet is not None:
                fleet.close()
            orch.close()
        wall = time.perf_counter() - wall0
        result = {
            "success": bool(out.success),
            "reason": out.reason,
            "scenario": sc.name,
            "seed": seed,
            "objects": {o.id: [round(v, 4) for v in truth[o.id]] for o in sc.objects},
            "goal_errors": goal_errors(sc, truth),
            "primitives_executed": out.primitives_executed,
            "primitives": [h.get("primitive", "") for h in out.history if "primitive" in h],
            "replans": out.replans,
            "failures": out.failures,
            "planned": plan_summary(sc, plan),
            "sim_time_s": round(sim_time, 3),
            "wall_time_s": round(wall, 3),
            "real_time_factor": round(sim_time / wall, 3) if wall > 0 else None,
            "out_dir": str(folder),
            "exec_runs": journals,
            "duplicate_runs": sorted(f"{c}:{sid}" for c, j in journals.items() for sid, n in j.items() if n > 1),
            "gs_exec_log": gs_exec,
            "faults": fault_stats,
            "recoveries": getattr(execu, "recoveries", 0),
            "signed": key is not None,
        }
        result["success"], extra = task_success(sc, out, truth)
        result.update(extra)
        rec.summary(result)
    _write_report(folder, sc, plan)
    return result


class PoseSource:
    """Poses the ground station sees: tracked from rendered frames, or physics truth with --no-camera.

    Also used by the `hil` calibration executor (hil/calibration.py)."""

    def __init__(self, sc: Scenario, orch: Orchestrator, camera: bool, faults: FaultInjector | None = None) -> None:
        self.orch = orch
        self.camera = camera
        self.faults = faults
        self.rest = RestDetector()
        self.latest = None
        self.latest_t = -1.0
        self.fresh_for = 0.1              # s: a tracked state older than this is not fed (frames dropped)
        if camera:
            from groundstation.tracking import Tracker

            self.tracker = Tracker(sc, orch._camera.intrinsics)
            orch.on_frame(self._frame)

    def _frame(self, frame, t: float) -> None:
        if self.faults is not None and not self.faults.frame_ok(t):
            return                                  # dropped frame: the tracker never sees it
        self.latest = self.tracker.update(frame, t)
        self.latest_t = t

    def captured(self, now: float) -> float:
        """Capture time of the poses `read` returns: the frame's, or `now` for physics truth."""
        return self.latest_t if self.camera else now

    def read(self, now: float) -> tuple[dict[str, Pose], dict[str, bool]]:
        if not self.camera:
            if self.faults is not None and not self.faults.frame_ok(now):
                return {}, {}
            poses = self.orch.world.poses()
            return poses, self.rest.update(now, poses)
        st = self.latest
        if st is None or now - self.latest_t > self.fresh_for:
            return {}, {}
        poses = st.poses()
        stopped = {k: bool(e.stopped) for k, e in st.entities.items() if k in poses}
        return poses, stopped


_PoseSource = PoseSource        # the old private name


def _write_report(folder: Path, sc: Scenario, plan: Any) -> None:
    try:
        from groundstation.fleet.records import read_events
        from groundstation.report import tracks_from_events, write_report

        tracks = tracks_from_events(read_events(folder / "events.jsonl"))
        write_report(folder, sc, tracks, planned=None)
    except Exception as exc:  # noqa: BLE001 - a report problem must not lose the run's records
        _stderr(f"tailbot sim: report PNG not written ({exc})")


def main(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    if args.max_time is not None and not (args.max_time > 0 and math.isfinite(args.max_time)):
        raise BadInput(f"--max-time must be a positive number of seconds, got {args.max_time}")
    seed = sc.seed if args.seed is None else args.seed
    faults = plan_from_args(getattr(args, "link_loss", None), getattr(args, "link_corrupt", None),
                            getattr(args, "link_outage", None) or (), getattr(args, "camera_dropout", None),
                            getattr(args, "reboot", None) or (), getattr(args, "stall", None) or (), seed=seed,
                            link_duplicate=getattr(args, "link_duplicate", None))
    opts = SimOptions(seed=args.seed, out=args.out, python=args.python, camera=not args.no_camera,
                      heap=getattr(args, "heap", None),
                      realtime=args.realtime, max_time=args.max_time, model=args.model, progress=True,
                      faults=faults, sign=bool(getattr(args, "sign", False)))
    res = run_scenario(sc, opts)
    if args.json:
        print(json.dumps(res))
    else:
        _print_table(res)
    return 0 if res["success"] else 1


def _print_table(res: dict[str, Any]) -> None:
    print(f"scenario {res['scenario']} seed {res['seed']}: {'SUCCESS' if res['success'] else 'FAILED'}"
          f" - {res['reason']}")
    print(f"{'object':<8} {'x':>8} {'y':>8} {'theta':>8} {'goal err':>9}")
    for oid, p in res["objects"].items():
        e = res["goal_errors"].get(oid)
        es = f"{e:9.3f}" if e is not None else f"{'-':>9}"
        print(f"{oid:<8} {p[0]:8.3f} {p[1]:8.3f} {p[2]:8.3f} {es}")
    print(f"primitives executed: {res['primitives_executed']} ({' '.join(res.get('primitives', []))})")
    print(f"sim time {res['sim_time_s']:.1f} s, wall {res['wall_time_s']:.1f} s, "
          f"real-time factor {res['real_time_factor']}x; records in {res['out_dir']}")

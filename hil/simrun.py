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
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from groundstation.errors import BadInput
from groundstation.fleet.link import CarLink
from groundstation.fleet.loop import Fleet
from groundstation.fleet.records import RunRecorder, new_run_dir
from groundstation.geometry import Pose
from groundstation.runtime import GuardConfig, Guards, LoopConfig, OperatorLog, Runtime
from groundstation.runtime.result import run_result, write_run_report
from groundstation.scenario import Scenario, load_scenario
from groundstation.task_setup import parse_preferences, prepare, with_planner
from groundstation.view.options import ViewOptions, view_options
from groundstation.view.scene import scene_json
from hil.backends import LockstepClock, pose_source
from hil.faults import FaultInjector, FaultPlan, plan_from_namespace, plan_from_table
from hil.inproc import loop_pose_lag, provision_firmware_params
from hil.orchestrator import Orchestrator
from hil.radio import RadioParams
from hil.tags import with_default_tags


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
    view: ViewOptions | None = None   # --view: serve the live page of the run


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def fault_plan(sc: Scenario, seed: int, opts: SimOptions) -> FaultPlan:
    plan = plan_from_table((sc.hil or {}).get("faults"), sc.source, seed)
    if opts.faults is not None:
        plan = plan.merged(opts.faults)
    return replace(plan, seed=seed).check_cars(r.id for r in sc.robots)


def provision_keys(orch: Orchestrator, key: bytes) -> None:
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


@dataclass
class _Outcome:
    """What one run of the loop leaves for the result document (read before the rig is closed)."""

    execu: Any
    end: Any
    truth: dict[str, Pose]
    sim_time: float
    journals: dict[str, dict[str, int]]
    fault_stats: dict[str, Any]
    gs_exec: dict[str, dict[str, Any]]


def _log_start(log: OperatorLog, sc: Scenario, seed: int, plan: Any, scene: dict[str, Any],
               assigned: dict[str, Any], faults: FaultPlan) -> None:
    """The run's opening events (plan, scene, assigned tags, injected faults) and their notes."""
    log.event(0.0, "plan", scenario=sc.name, seed=seed, plan=plan.to_json())
    log.event(0.0, "scene", **scene)
    if assigned:
        log.event(0.0, "tags_assigned", **assigned)
        _stderr("tailbot sim: the scenario gives no tags for " + ", ".join(
            sorted(assigned.get("tags", {})) + (["the floor markers"] if "markers" in assigned else []))
            + "; assigned from the HIL's free ranges (recorded as tags_assigned)")
    if not faults.empty:
        log.event(0.0, "faults", faults=faults.describe())
        _stderr("tailbot sim: injected faults: " + "; ".join(faults.describe()))


def _run_loop(sc: Scenario, opts: SimOptions, orch: Orchestrator, log: OperatorLog, faults: FaultPlan,
              make_exec: Callable[..., Any], max_time: float, key: bytes | None, live: Any,
              on_runtime: Callable[[Runtime, Any], None] | None) -> _Outcome:
    """Start the rig, link the ground station to it, run the runtime to its end; the fleet and the
    rig are closed on the way out, whatever happens."""
    fleet = None
    try:
        orch.start()
        injector = FaultInjector(faults, orch, notify=_stderr)
        links = {r.id: CarLink.open(r.id, orch.pty_path(r.id), sysid=orch.sysid(r.id), recorder=log, key=key)
                 for r in sc.robots}
        fleet = Fleet(links, recorder=log)
        execu = make_exec(fleet, {r.id: orch.sysid(r.id) for r in sc.robots}, log.event)
        guards = Guards([r.id for r in sc.robots] + [o.id for o in sc.objects],
                        GuardConfig(tracking_lost_after=opts.tracking_stop_after, max_time=max_time,
                                    budget_label="simulated-time"))
        source = pose_source(sc, orch, opts.camera, injector)
        runtime = Runtime(fleet, execu, LockstepClock(orch, injector, tick_ahead=True), source,
                          guards, log=log, config=LoopConfig(cycle=opts.cycle,
                                                             progress_every=5.0 if opts.progress else 0.0))
        if live is not None:
            from groundstation.view.state import hil_truth

            live.attach(runtime, truth=hil_truth(orch))
            live.camera(source)
        if on_runtime is not None:
            on_runtime(runtime, orch)
        end = runtime.run()
        return _Outcome(execu, end, orch.world.poses(), orch.clock.now(), _exec_journals(orch), injector.stats(),
                        {c: {str(k): v for k, v in link.session.exec_log.items()} for c, link in links.items()})
    finally:
        if live is not None:
            live.close()
        if fleet is not None:
            fleet.close()
        orch.close()


def run_scenario(sc: Scenario, opts: SimOptions,
                 on_runtime: Callable[[Runtime, Any], None] | None = None) -> dict[str, Any]:
    """Run the scenario to the end; returns the CONTRACTS.md `tailbot sim` JSON document.

    A shell over `groundstation.runtime.Runtime` with the HIL's backends (hil/backends.py): the same
    loop, guards and stop path as `tailbot run`. `on_runtime(runtime, orch)` is called once the
    runtime is built, before it runs (benchmarks add observers there)."""
    seed = sc.seed if opts.seed is None else opts.seed
    wall0 = time.perf_counter()
    faults = fault_plan(sc, seed, opts)
    radio = faults.radio(RadioParams.from_table((sc.hil or {}).get("radio")))
    sc, assigned = with_default_tags(sc) if opts.camera else (sc, {})
    plan, make_exec = prepare(sc, seed, model=opts.model, nodes=opts.nodes)
    max_time = opts.max_time or (600.0 if sc.task.kind == "single" else 1200.0)
    folder = new_run_dir(opts.out, base="runs", label=sc.name)
    scene = scene_json(sc)
    live = None
    if opts.view is not None:
        from groundstation.view.live import LiveView

        live = LiveView(scene, opts.view, "tailbot sim").start()
    with RunRecorder(folder) as rec0:
        log = OperatorLog(live.tap(rec0) if live is not None else rec0, "sim")
        _log_start(log, sc, seed, plan, scene, assigned, faults)
        orch = Orchestrator(sc, seed, python=opts.python, camera=opts.camera, realtime=opts.realtime,
                            radio_params=radio, camera_hz=opts.camera_hz, heap=opts.heap)
        provision_firmware_params(orch, loop_pose_lag(orch, opts.cycle))   # STEER_MAX, POSE_LAG of this rig
        key = None
        if opts.sign:
            import secrets

            key = secrets.token_bytes(32)
            provision_keys(orch, key)
            log.event(0.0, "signing", enabled=True)
        out = _run_loop(sc, opts, orch, log, faults, make_exec, max_time, key, live, on_runtime)
        wall = time.perf_counter() - wall0
        journals = out.journals
        result = run_result(
            sc, out.execu, plan, out.truth, seed=seed, folder=folder, end=out.end,
            sim_time_s=round(out.sim_time, 3), wall_time_s=round(wall, 3),
            real_time_factor=round(out.sim_time / wall, 3) if wall > 0 else None,
            exec_runs=journals,
            duplicate_runs=sorted(f"{c}:{sid}" for c, j in journals.items() for sid, n in j.items() if n > 1),
            gs_exec_log=out.gs_exec, faults=out.fault_stats, signed=key is not None,
            tags_assigned=assigned or None)
        log.summary(result)
    write_run_report(folder, sc, "tailbot sim")
    return result


def main(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    prefs = getattr(args, "preferences", None)
    if prefs is not None or getattr(args, "variant", None) is not None:
        sc = with_planner(sc, variant=getattr(args, "variant", None),
                          preferences=parse_preferences(prefs) if prefs is not None else None)
    if args.max_time is not None and not (args.max_time > 0 and math.isfinite(args.max_time)):
        raise BadInput(f"--max-time must be a positive number of seconds, got {args.max_time}")
    seed = sc.seed if args.seed is None else args.seed
    faults = plan_from_namespace(args, seed)
    opts = SimOptions(seed=args.seed, out=args.out, python=args.python, camera=not args.no_camera,
                      heap=getattr(args, "heap", None),
                      realtime=args.realtime, max_time=args.max_time, model=args.model, progress=True,
                      faults=faults, sign=bool(getattr(args, "sign", False)), view=view_options(args))
    video = getattr(args, "video", None)
    if video is not None and not str(video).lower().endswith(".mp4"):
        raise BadInput(f"--video {video}: give a file ending in .mp4")
    if video is not None and not Path(video).resolve().parent.is_dir():
        raise BadInput(f"--video {video}: folder {Path(video).parent} does not exist; create it or choose another path")
    res = run_scenario(sc, opts)
    if video is not None:
        from groundstation.view.replay import load_run
        from groundstation.view.video import write_video

        scene, doc = load_run(res["out_dir"])
        _stderr(f"tailbot sim: wrote {video} ({write_video(scene, doc, video)} frames)")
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

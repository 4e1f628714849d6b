"""`tailbot run SCENARIO --link ID=URL ... --source SRC`: a lab run with real cars and an overhead camera.

A shell over `groundstation.runtime.Runtime` (the loop `tailbot sim` runs too) with the lab's
backends: the wall clock, and the Tracker on the camera's frames read in a thread. The runtime's
guards stop every car when tracking is lost, a link stays lost, the wall-clock budget is used up,
the camera stream ends, or the operator presses Ctrl-C; the records are written in every case.
Before the executive is built (and so before any car is armed) the preflight checks run on the
open links and camera (groundstation/preflight/); a failed check refuses the run (exit 1, the
checklist in summary.json) unless `--skip-check NAME` names it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from groundstation.commands.lab_options import (
    add_check_arguments,
    add_lab_arguments,
    check_numbers,
    check_source,
    limits,
    open_camera,
    parse_links,
    require_tags,
    signing_key,
    warm_up,
)
from groundstation.errors import BadInput, CameraError, LinkError
from groundstation.fleet.link import CarLink
from groundstation.fleet.loop import Fleet
from groundstation.fleet.records import RunRecorder, new_run_dir
from groundstation.preflight import Checklist, parse_skips, preflight, run_plan
from groundstation.runtime import CameraPoses, GuardConfig, Guards, OperatorLog, Runtime, WallClock
from groundstation.runtime.lab import LiveSysids, freeze_heap, wait_for_cars
from groundstation.runtime.loop import RunEnd
from groundstation.runtime.result import run_result, write_run_report
from groundstation.scenario import Scenario, load_scenario
from groundstation.task_setup import prepare
from groundstation.view.options import add_view_arguments, view_options
from groundstation.view.scene import scene_json

__all__ = ["LiveSysids", "lab_key", "parse_links", "register", "require_tags", "run", "signing_key", "wait_for_cars"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="a lab run: real cars over MAVLink links and an overhead camera",
                       description="Plan the scenario's task, then track, dispatch and monitor real cars.")
    add_lab_arguments(p, no_sign_help="run unsigned even when a key exists (not recommended)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--out", default=None, help="output folder (new or empty; default runs/<timestamp>)")
    p.add_argument("--max-time", type=float, default=1800.0, help="wall-clock budget in seconds")
    p.add_argument("--connect-timeout", type=float, default=15.0,
                   help="seconds to wait for every car's first heartbeat (default 15)")
    p.add_argument("--clear-estop", action="store_true",
                   help="clear a car's latched emergency stop when arming (after checking the car is safe)")
    p.add_argument("--tracking-timeout", type=float, default=5.0,
                   help="stop every car when a car or task object is untracked this long (s, default 5)")
    add_check_arguments(p)
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    add_view_arguments(p)
    p.set_defaults(func=run)


def lab_key(args: argparse.Namespace) -> bytes | None:
    """`tailbot run`'s --key-file / --no-sign (see signing_key)."""
    return signing_key(args.key_file, args.no_sign)


def run(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    require_tags(sc)
    urls = parse_links(sc, args.link)
    for name in ("max_time", "connect_timeout", "tracking_timeout"):
        v = getattr(args, name, None)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise BadInput(f"--{name.replace('_', '-')} must be a positive number of seconds, got {v}")
    check_numbers(args)
    check_source(args.source)
    skips = parse_skips(getattr(args, "skip_check", None) or [])
    view = view_options(args)
    key = lab_key(args)
    seed = sc.seed if args.seed is None else args.seed
    plan, make = prepare(sc, seed, clear_estop=bool(getattr(args, "clear_estop", False)))
    folder = new_run_dir(args.out, base="runs", label=sc.name)
    clock = WallClock()
    res: dict[str, Any]
    scene = scene_json(sc)
    live = None
    if view is not None:
        from groundstation.view.live import LiveView

        live = LiveView(scene, view, "tailbot run").start()
    with RunRecorder(folder) as rec:
        log = OperatorLog(live.tap(rec) if live is not None else rec, "wall")
        log.event(0.0, "plan", scenario=sc.name, seed=seed, plan=plan.to_json())
        log.event(0.0, "scene", **scene)
        if getattr(args, "clear_estop", False):
            log.event(0.0, "clear_estop", reason="operator asked to clear latched emergency stops (--clear-estop)")
        fleet: Fleet | None = None
        poses: CameraPoses | None = None
        try:
            warm_up()     # OpenCV's import holds the interpreter ~1 s: before the links (and their heartbeats) start
            freeze_heap()     # the one full collection, also before the links: it stops every thread
            links = {car: CarLink.open(car, url, sysid=None, recorder=log, key=key) for car, url in urls.items()}
            fleet = Fleet(links, recorder=log)
            fleet.keep_heartbeats(clock.now)          # planning and compiling must not starve the cars' failsafe
            wait_for_cars(fleet, urls, clock.now, args.connect_timeout)
            poses, meter = open_camera(sc, args.source, args.backend, clock.now)
            # the pre-arm checks: nothing is armed (the executive not even built) unless they pass
            checks = preflight(sc, fleet, urls, poses, meter, clock.now,
                               run_plan(sc, key is not None, bool(getattr(args, "clear_estop", False))),
                               records=folder, max_time=args.max_time, skips=skips, lim=limits(args))
            log.event(clock.now(), "preflight", **checks.to_json())
            for line in checks.lines():
                print(f"tailbot run: {line}", file=sys.stderr)
            if not checks.passed:
                return _refused(sc, folder, rec, log, clock, seed, checks, args.json)
            execu = make(fleet, LiveSysids(links), log.event)
            if hasattr(execu, "compile_in_thread"):
                execu.compile_in_thread = True        # compile beside the loop: poses and links go on meanwhile
            guards = Guards([r.id for r in sc.robots] + [o.id for o in sc.objects],
                            GuardConfig(tracking_lost_after=args.tracking_timeout, max_time=args.max_time,
                                        link_lost_after=max(args.connect_timeout, 5.0), budget_label="wall-clock"),
                            start=clock.now())
            runtime = Runtime(fleet, execu, clock, poses, guards, log=log)
            freeze_heap(collect=False)                # the setup's objects out of the collector's reach (no pause)
            if live is not None:
                live.attach(runtime)
                live.camera(poses)
            end = runtime.run()
            final = dict(runtime.known.poses)
        except (LinkError, CameraError) as exc:
            return _failed_start(sc, folder, rec, log, fleet, clock, seed, exc, args.json)
        finally:
            if live is not None:
                live.close()
            if poses is not None:
                poses.close()
            if fleet is not None:
                fleet.close()
        res = run_result(sc, execu, plan, final, seed=seed, folder=folder, end=end,
                         wall_time_s=round(clock.now(), 3), signed=key is not None, started=True,
                         preflight=checks.to_json())
        rec.summary(res)
    write_run_report(folder, sc, "tailbot run")
    if not res["success"]:
        print(f"tailbot run: {res['reason']}", file=sys.stderr)
    print(json.dumps(res) if args.json else f"{sc.name}: {'SUCCESS' if res['success'] else 'FAILED'} - "
          f"{res['reason']}; records in {folder}")
    return 0 if res["success"] else 1


def _refused(sc: Scenario, folder: Path, rec: RunRecorder, log: OperatorLog, clock: WallClock, seed: int,
             checks: Checklist, as_json: bool) -> int:
    """A preflight check failed: nothing was armed; the summary holds the checklist (exit 1)."""
    now = clock.now()
    reason = checks.reason()
    log.event(now, "finished", success=False, reason=reason)
    doc = {"success": False, "reason": reason, "scenario": sc.name, "seed": seed, "started": False,
           "stopped_by": "preflight", "stop_acknowledged": {}, "out_dir": str(folder), "wall_time_s": round(now, 3),
           "preflight": checks.to_json()}
    rec.summary(doc)
    print(f"tailbot run: refused to arm: {reason}", file=sys.stderr)
    if as_json:
        print(json.dumps(doc))
    return 1


def _failed_start(sc: Scenario, folder: Path, rec: RunRecorder, log: OperatorLog, fleet: Fleet | None,
                  clock: WallClock, seed: int, exc: Exception, as_json: bool) -> int:
    """A link or the camera failed: stop every car reached, keep the records, say why (exit 1)."""
    now = clock.now()
    acked: dict[str, bool] = {}
    if fleet is not None:
        try:
            ops = fleet.interrupt(now, str(exc))
            for _ in range(50):
                if all(op.done for op in ops.values()):
                    break
                clock.advance(0.02)
                fleet.poll(clock.now())
            acked = {c: bool(op.done and op.ok) for c, op in ops.items()}
        except LinkError:
            pass
    reason = f"{exc}"
    log.event(now, "finished", success=False, reason=reason)
    doc = {"success": False, "reason": reason, "scenario": sc.name, "seed": seed, "started": False,
           "stopped_by": "link" if isinstance(exc, LinkError) else "camera", "stop_acknowledged": acked,
           "out_dir": str(folder), "wall_time_s": round(now, 3)}
    rec.summary(doc)
    end = RunEnd("link" if isinstance(exc, LinkError) else "camera", reason, acked)
    print(f"tailbot run: {end.reason}", file=sys.stderr)
    if as_json:
        print(json.dumps(doc))
    return 1

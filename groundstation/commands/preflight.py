"""`tailbot preflight SCENARIO --link ID=URL ... --source SRC [--json]`: the pre-arm checks on their own.

The same checks `tailbot run` passes before it arms anything (groundstation/preflight/): camera,
markers and arena fit, every car and object seen inside the arena and clear of the others, each
car's link, build, signing, parameters, emergency stop, hall sensor and clock, and disk space. The
checklist goes to stderr (or JSON to stdout); exit 0 when every check passed (or was skipped by
name with --skip-check), 1 when one failed, 2 on bad input. Nothing is armed and nothing is set.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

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
from groundstation.errors import CameraError
from groundstation.fleet.link import CarLink
from groundstation.fleet.loop import Fleet
from groundstation.preflight import CHECKS, FrameMeter, parse_skips, preflight, run_plan, wait_heard
from groundstation.runtime import CameraPoses, WallClock
from groundstation.scenario import load_scenario


def register(sub: argparse._SubParsersAction) -> None:
    checks = "; ".join(f"{n}: {d}" for n, d in CHECKS.items())
    p = sub.add_parser("preflight", help="the pre-arm checks of a lab run (camera, cars, parameters, build, disk)",
                       description="Run the checks `tailbot run` passes before it arms anything, and print the "
                                   f"checklist. Checks - {checks}.")
    add_lab_arguments(p, no_sign_help="check for an unsigned run even when a key exists")
    p.add_argument("--connect-timeout", type=float, default=15.0,
                   help="seconds to wait for every car's first heartbeat (default 15)")
    p.add_argument("--clear-estop", action="store_true",
                   help="the run will clear latched emergency stops (`tailbot run --clear-estop`): not a failure")
    p.add_argument("--max-time", type=float, default=1800.0,
                   help="the run's wall-clock budget in seconds, for the disk check (default 1800)")
    p.add_argument("--out", default=None, help="where the run's records will go, for the disk check (default runs/)")
    add_check_arguments(p)
    p.add_argument("--json", action="store_true", help="print the checklist as one JSON document")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    require_tags(sc, "tailbot preflight")
    urls = parse_links(sc, args.link)
    check_numbers(args)
    check_source(args.source)
    skips = parse_skips(args.skip_check)
    key = signing_key(args.key_file, args.no_sign, "tailbot preflight")
    warm_up()
    clock = WallClock()
    t0 = time.monotonic()
    links: dict[str, CarLink] = {}
    poses: CameraPoses | None = None
    try:
        for car, url in urls.items():
            links[car] = CarLink.open(car, url, sysid=None, key=key)
        fleet = Fleet(links)
        wait_heard(fleet, clock.now, args.connect_timeout)
        meter: FrameMeter | None = None
        cam_error = None
        try:
            poses, meter = open_camera(sc, args.source, args.backend, clock.now)
        except CameraError as exc:
            cam_error = str(exc)
        result = preflight(sc, fleet, urls, poses, meter, clock.now, run_plan(sc, key is not None, args.clear_estop),
                           records=Path(args.out or "runs"), max_time=args.max_time, skips=skips,
                           camera_error=cam_error, lim=limits(args), started=t0)
    finally:
        if poses is not None:
            poses.close()
        for link in links.values():
            link.close()
    for line in result.lines():
        print(line, file=sys.stderr)
    if args.json:
        print(json.dumps({"scenario": sc.name, **result.to_json()}))
    return 0 if result.passed else 1

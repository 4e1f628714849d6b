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
import math
import sys
import time
from pathlib import Path
from typing import Any

from groundstation.errors import BadInput, CameraError
from groundstation.fleet.link import CarLink
from groundstation.fleet.loop import Fleet
from groundstation.preflight import (
    CHECKS,
    NOT_SKIPPABLE,
    FrameMeter,
    Limits,
    parse_skips,
    preflight,
    run_plan,
    wait_heard,
)
from groundstation.runtime import CameraPoses, WallClock
from groundstation.scenario import Scenario, load_scenario


def add_lab_arguments(p: argparse.ArgumentParser, no_sign_help: str) -> None:
    """SCENARIO, --link, --source, --backend, --key-file, --no-sign: what a lab command connects with."""
    p.add_argument("scenario", help="scenario file or shipped name")
    p.add_argument("--link", action="append", default=[], metavar="ID=URL", required=True,
                   help="a car's link, e.g. r1=/dev/ttyUSB0,57600 or r1=tcp:127.0.0.1:5760 (repeat per car)")
    p.add_argument("--source", required=True, help="camera index, video file, image folder or stream URL")
    p.add_argument("--backend", default="aruco", choices=("aruco", "apriltag"), help="tag detector")
    p.add_argument("--key-file", default=None,
                   help="MAVLink signing key (default ~/.config/tailbot/signing.key when it exists; see `tailbot keys`)")
    p.add_argument("--no-sign", action="store_true", help=no_sign_help)


def add_check_arguments(p: argparse.ArgumentParser) -> None:
    """--skip-check and --camera-fps, shared with `tailbot run`."""
    names = ", ".join(n for n in CHECKS if n not in NOT_SKIPPABLE)
    p.add_argument("--skip-check", action="append", default=[], metavar="NAME",
                   help=f"skip one preflight check by name (repeat per check; never all at once): {names}")
    p.add_argument("--camera-fps", type=float, default=None,
                   help="the camera's nominal frame rate: the frame_rate check then wants 70%% of it (default: only "
                        "the loop's minimum, 5 Hz)")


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


def check_numbers(args: argparse.Namespace) -> None:
    for name in ("max_time", "connect_timeout", "tracking_timeout", "camera_fps"):
        v = getattr(args, name, None)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise BadInput(f"--{name.replace('_', '-')} must be a positive number, got {v}")


def open_camera(sc: Scenario, source: str, backend: str, clock: Any) -> tuple[CameraPoses, FrameMeter]:
    """The run's camera path (CameraPoses over the Tracker) with a FrameMeter in front (CameraError)."""
    from groundstation.tracking import Tracker, open_source

    meter = FrameMeter(open_source(source))
    return CameraPoses(meter, Tracker(sc, None, backend=backend), clock), meter


def warm_up() -> None:
    """Load OpenCV and the MAVLink dialect (seconds on a loaded machine, once per process) before the
    preflight's clock starts: module loading is not what the checks cost."""
    from pymavlink import mavutil

    import groundstation.tracking  # noqa: F401
    from groundstation.fleet.link import dialect_name

    mavutil.set_dialect(dialect_name())


def limits(args: argparse.Namespace) -> Limits:
    return Limits(declared_fps=args.camera_fps) if getattr(args, "camera_fps", None) else Limits()


def run(args: argparse.Namespace) -> int:
    from groundstation.commands.run import check_source, parse_links, require_tags, signing_key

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

"""`tailbot sim`: a scenario end to end in the HIL harness, or `tailbot sim vehicle` (one SITL-style car).

`sim vehicle` keeps its own option set (hil.vehicle.add_arguments); argparse cannot mix an optional
positional SCENARIO with a sub-command, so `vehicle` is recognised as the first word.
"""

from __future__ import annotations

import argparse
from typing import Any

from groundstation import cli_args as ca
from groundstation.view.options import add_view_arguments
from hil import vehicle


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sim",
        help="run a scenario end to end in the HIL harness; `sim vehicle` serves one simulated car",
        description="Run SCENARIO (a TOML file or shipped name; default: the dissertation's single-object task) "
        "through the whole loop: firmware under MicroPython, simulated radio, physics, virtual camera, "
        "tracking, planning and dispatch. `tailbot sim vehicle --link URL` instead serves one simulated "
        "car over MAVLink for a GCS (see `tailbot sim vehicle --help`).",
    )
    p.add_argument("scenario", nargs="?", default=None, help="scenario file or shipped name, or `vehicle`")
    p.add_argument("--seed", type=ca.seed, default=None, help="random seed (default: the scenario's)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.add_argument("--out", type=ca.output_dir, default=None, help="output folder (new or empty; default runs/<timestamp>)")
    p.add_argument("--python", default="micropython", choices=("micropython", "cpython"),
                   help="interpreter for the firmware (default micropython)")
    p.add_argument("--realtime", action="store_true", help="pace the simulation to the wall clock")
    p.add_argument("--max-time", type=ca.positive, default=None, help="simulated-time budget in seconds")
    p.add_argument("--no-camera", action="store_true",
                   help="feed poses from physics instead of rendering frames and tracking tags")
    p.add_argument("--heap", default=None, metavar="SIZE",
                   help="firmware MicroPython heap, e.g. 128k (default: the board file's declared heap)")
    p.add_argument("--model", type=_model, default=None, help="primitive model file or name (default: the scenario's)")
    p.add_argument("--variant", default=None, choices=("simple", "adjustable", "adjustable+replanning"),
                   help="single-object planner variant (default: the scenario's planner.variant)")
    p.add_argument("--preferences", default=None, metavar="time=A,safety=C",
                   help="preference vector alpha: two of time/accuracy/safety, the third is 1 - the others "
                        "(three must sum to 1; default: the scenario's planner.preferences)")
    add_fault_arguments(p)
    p.add_argument("--sign", action="store_true",
                   help="MAVLink 2 signing: a fresh key provisioned into every car before boot, all links signed")
    add_view_arguments(p)
    p.add_argument("--video", default=None, metavar="FILE.mp4",
                   help="also write a top-down video of the run from its records (as `tailbot view --export`)")
    p.set_defaults(func=run)


def add_fault_arguments(p: argparse.ArgumentParser) -> None:
    """The fault-injection flags, shared by `tailbot sim` and `tailbot sim serve`."""
    f = p.add_argument_group("fault injection (seeded by --seed; adds to the scenario's [hil.faults])")
    f.add_argument("--link-loss", type=ca.probability, default=None, metavar="P", help="radio packet loss probability 0..1")
    f.add_argument("--link-corrupt", type=ca.probability, default=None, metavar="P",
                   help="probability 0..1 that a radio packet has a flipped bit")
    f.add_argument("--link-duplicate", type=ca.probability, default=None, metavar="P",
                   help="probability 0..1 that a radio packet arrives twice")
    f.add_argument("--link-outage", action="append", type=_window("--link-outage"), default=[], metavar="START:DURATION",
                   help="radio outage in sim seconds, e.g. 20:5 (repeatable)")
    f.add_argument("--camera-dropout", type=_dropout, default=None, metavar="P|START:DURATION",
                   help="drop camera frames with probability P, or all frames in a window")
    f.add_argument("--reboot", action="append", type=_car_fault("--reboot", False), default=[], metavar="CAR@T", help="power-cycle CAR at T s (repeatable)")
    f.add_argument("--stall", action="append", type=_car_fault("--stall", True), default=[], metavar="CAR@T[:DURATION]",
                   help="block CAR's wheels at T s for DURATION s (default 5; repeatable)")
    f.add_argument("--car-link-outage", action="append", type=_car_fault("--car-link-outage", True), default=[],
                   metavar="CAR@START:DURATION", help="only CAR's radio out, e.g. r2@40:3 (repeatable)")
    f.add_argument("--gcs-heartbeat-drop", action="append", type=_window("--gcs-heartbeat-drop"), default=[],
                   metavar="START:DURATION",
                   help="drop every GCS HEARTBEAT to every car in this window, the rest of the traffic flows "
                        "(a ground station whose heartbeat stalls; repeatable)")


def _window(flag: str):
    from hil.faults import parse_window

    return ca.checked_by(lambda text: parse_window(text, flag), "START:DURATION")


def _car_fault(flag: str, with_duration: bool):
    from hil.faults import parse_car_fault

    return ca.checked_by(lambda text: parse_car_fault(text, flag, with_duration), "CAR@T")


def _model(text: str) -> str:
    """--model: a model file or name that loads (checked before any run folder exists)."""
    from groundstation.planning.models import load_model

    return ca.checked_by(load_model, "MODEL")(text)


def _dropout(text: str) -> str:
    """--camera-dropout: a probability P or a START:DURATION window."""
    from hil.faults import plan_from_args

    return ca.checked_by(lambda t: plan_from_args(camera_dropout=t), "P|START:DURATION")(text)


def vehicle_main(argv: list[str]) -> int:
    """`tailbot sim vehicle ...` (groundstation.cli routes it here before the main parser)."""
    vp = ca.Parser(prog="tailbot sim vehicle",
                   description="One simulated car serving MAVLink on URL (like ArduPilot SITL).")
    vehicle.add_arguments(vp)
    return _parse_and_run(vp, argv, vehicle.run)


def serve_main(argv: list[str]) -> int:
    """`tailbot sim serve ...` (groundstation.cli routes it here before the main parser)."""
    from hil import serve

    sp = ca.Parser(prog="tailbot sim serve", description=serve.__doc__.splitlines()[0])
    serve.add_arguments(sp)
    add_fault_arguments(sp)
    return _parse_and_run(sp, argv, serve.main)


def _parse_and_run(parser: argparse.ArgumentParser, argv: list[str], main: Any) -> int:
    """The checked parse of a directly routed command: --help (0) or a one-line argument error (2)."""
    ca.harden(parser)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 2
    return int(main(args) or 0)


def run(args: argparse.Namespace) -> int:
    if args.scenario == "vehicle":
        return vehicle_main([])
    from hil import simrun

    return simrun.main(args)

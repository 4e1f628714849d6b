"""`tailbot sim`: a scenario end to end in the HIL harness, or `tailbot sim vehicle` (one SITL-style car).

`sim vehicle` keeps its own option set (hil.vehicle.add_arguments); argparse cannot mix an optional
positional SCENARIO with a sub-command, so `vehicle` is recognised as the first word.
"""

from __future__ import annotations

import argparse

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
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.add_argument("--out", default=None, help="output folder (new or empty; default runs/<timestamp>)")
    p.add_argument("--python", default="micropython", choices=("micropython", "cpython"),
                   help="interpreter for the firmware (default micropython)")
    p.add_argument("--realtime", action="store_true", help="pace the simulation to the wall clock")
    p.add_argument("--max-time", type=float, default=None, help="simulated-time budget in seconds")
    p.add_argument("--no-camera", action="store_true",
                   help="feed poses from physics instead of rendering frames and tracking tags")
    p.add_argument("--model", default=None, help="primitive model file or name (default: the scenario's)")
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
    f.add_argument("--link-loss", type=float, default=None, metavar="P", help="radio packet loss probability 0..1")
    f.add_argument("--link-corrupt", type=float, default=None, metavar="P",
                   help="probability 0..1 that a radio packet has a flipped bit")
    f.add_argument("--link-duplicate", type=float, default=None, metavar="P",
                   help="probability 0..1 that a radio packet arrives twice")
    f.add_argument("--link-outage", action="append", default=[], metavar="START:DURATION",
                   help="radio outage in sim seconds, e.g. 20:5 (repeatable)")
    f.add_argument("--camera-dropout", default=None, metavar="P|START:DURATION",
                   help="drop camera frames with probability P, or all frames in a window")
    f.add_argument("--reboot", action="append", default=[], metavar="CAR@T", help="power-cycle CAR at T s (repeatable)")
    f.add_argument("--stall", action="append", default=[], metavar="CAR@T[:DURATION]",
                   help="block CAR's wheels at T s for DURATION s (default 5; repeatable)")


def vehicle_main(argv: list[str]) -> int:
    """`tailbot sim vehicle ...` (groundstation.cli routes it here before the main parser)."""
    vp = argparse.ArgumentParser(prog="tailbot sim vehicle",
                                 description="One simulated car serving MAVLink on URL (like ArduPilot SITL).")
    vehicle.add_arguments(vp)
    return vehicle.run(vp.parse_args(argv))


def serve_main(argv: list[str]) -> int:
    """`tailbot sim serve ...` (groundstation.cli routes it here before the main parser)."""
    from hil import serve

    sp = argparse.ArgumentParser(prog="tailbot sim serve", description=serve.__doc__.splitlines()[0])
    serve.add_arguments(sp)
    add_fault_arguments(sp)
    return serve.main(sp.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    if args.scenario == "vehicle":
        return vehicle_main([])
    from hil import simrun

    return simrun.main(args)

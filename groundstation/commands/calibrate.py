"""`tailbot calibrate camera|arena|...`: calibration front doors, one module per sub-command.

Each module in CALIBRATORS exposes `register(subparsers)` adding its own sub-command parser (as
`groundstation/commands/plan.py` does for planners); add `primitives`, `tail`, `compare` here.
"""

from __future__ import annotations

import argparse
import importlib

# (sub-command, module exposing register(subparsers))
CALIBRATORS = [
    ("camera", "calibration.camera"),
    ("arena", "calibration.arena"),
    ("primitives", "calibration.runner"),
    ("tail", "calibration.tail"),
    ("compare", "calibration.compare"),
]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="calibrate the camera, the arena frame and the motion models")
    csub = p.add_subparsers(dest="calibrator", metavar="WHAT")
    csub.required = True
    for _, module in CALIBRATORS:
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if not (exc.name and module.startswith(exc.name)):
                raise
            continue
        mod.register(csub)

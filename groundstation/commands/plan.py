"""`tailbot plan single|multi`: the planners' front doors (the planning and MOCCT packages own them)."""

from __future__ import annotations

import argparse
import importlib

# (sub-subcommand, module exposing register(subparsers))
PLANNERS = [
    ("single", "groundstation.planning.cli"),
    ("multi", "groundstation.mocct.cli"),
]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="plan a single-object or multi-object task (JSON with --json)")
    psub = p.add_subparsers(dest="planner", metavar="KIND")
    psub.required = True
    for _, module in PLANNERS:
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if not (exc.name and module.startswith(exc.name)):
                raise
            continue
        mod.register(psub)

"""`tailbot sim`: the main job, a HIL run of a scenario end to end (filled in by the HIL/fleet work)."""

from __future__ import annotations

import argparse
import importlib


def register(sub: argparse._SubParsersAction) -> None:
    try:
        mod = importlib.import_module("hil.cli")
    except ModuleNotFoundError as exc:
        if not (exc.name and "hil.cli".startswith(exc.name)):
            raise
        p = sub.add_parser("sim", help="run a scenario in the HIL harness (not built yet)")
        p.add_argument("scenario", nargs="?")
        p.set_defaults(func=_not_built)
        return
    mod.register(sub)


def _not_built(args: argparse.Namespace) -> int:
    print("tailbot sim: the HIL harness is not built yet (see the HIL issue)")
    return 0

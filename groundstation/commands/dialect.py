"""`tailbot dialect install|status|path`: make the standard MAVLink tools read our logs.

Why: pymavlink's tools (`mavlogdump.py`, `mavgraph.py`) and MAVProxy find a dialect only as a module
inside pymavlink's own dialects/v20 folder; without it every TAILBOT_* message of a run.tlog shows
as UNKNOWN_530xx and `--dialect tailbot` crashes. `install` puts the generated module there.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dialect", help="install the Tailbot MAVLink dialect for pymavlink's tools (mavlogdump.py)",
                       description="install: copy the generated pymavlink module for protocol/tailbot.xml into "
                                   "pymavlink's dialects/v20 folder (then `mavlogdump.py --dialect tailbot "
                                   "run.tlog` decodes TAILBOT_* messages); status: exit 0 when installed and up "
                                   "to date, 1 when missing or stale; path: print where it goes.")
    p.add_argument("action", choices=("install", "status", "path"), help="what to do")
    p.add_argument("--target", default=None, metavar="DIR",
                   help="install into DIR instead of pymavlink's dialects/v20 (another environment's pymavlink)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from protocol.dialect import run_action

    return run_action(args.action, Path(args.target) if args.target else None)

"""`tailbot plan single|multi`: the planners' front doors (the planning and MOCCT packages own them)."""

from __future__ import annotations

import argparse

from groundstation.commands import add_group

PLANNERS = ["groundstation.planning.cli", "groundstation.mocct.cli"]


def register(sub: argparse._SubParsersAction) -> None:
    add_group(sub, "plan", "plan a single-object or multi-object task (JSON with --json)", PLANNERS)

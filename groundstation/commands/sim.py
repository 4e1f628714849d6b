"""`tailbot sim`: the main job, a HIL run of a scenario end to end (hil.cli owns the parser)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from hil import cli

    cli.register(sub)

"""CLI subcommands; each module exposes `register(subparsers)`."""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Sequence


def add_group(sub: argparse._SubParsersAction, name: str, help: str, modules: Sequence[str]) -> None:
    """A command whose sub-commands come from `modules` (each exposes `register(subparsers)`)."""
    p = sub.add_parser(name, help=help)
    group = p.add_subparsers(dest=f"{name}_command", metavar="WHAT")
    group.required = True
    for module in modules:
        importlib.import_module(module).register(group)

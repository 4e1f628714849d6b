"""`--view [PORT]` / `--view-host HOST`: the live view's options, shared by every entry point.

Kept apart from the server so that parsing them does not import the web library.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from groundstation.errors import BadInput

DEFAULT_PORT = 8765


@dataclass(frozen=True)
class ViewOptions:
    port: int = DEFAULT_PORT          # 0: any free port (the URL printed says which)
    host: str = "127.0.0.1"
    hz: float = 10.0                  # snapshots per second at most (wall clock)


def add_view_arguments(p: argparse.ArgumentParser) -> None:
    """`--view [PORT]` and `--view-host HOST`, the same on `tailbot sim`, `sim serve` and `run`."""
    g = p.add_argument_group("live view")
    g.add_argument("--view", nargs="?", const=DEFAULT_PORT, default=None, type=parse_view_port, metavar="PORT",
                   help=f"serve a live page of the run on PORT (default {DEFAULT_PORT}; 0 = any free port); "
                   "the URL with its control token is printed on stderr")
    g.add_argument("--view-host", default=None, metavar="HOST",
                   help="address the view listens on (default 127.0.0.1; 0.0.0.0 for the lab's network)")


def parse_view_port(text: str) -> int:
    try:
        port = int(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"--view takes a TCP port number, got {text!r} (e.g. --view 8765)") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"--view port {port} is not a TCP port (0-65535)")
    return port


def view_options(args: argparse.Namespace) -> ViewOptions | None:
    """The parsed `--view`/`--view-host`, or None; `--view-host` without `--view` is an error."""
    port, host = getattr(args, "view", None), getattr(args, "view_host", None)
    if port is None:
        if host is not None:
            raise BadInput("--view-host needs --view; add --view [PORT]")
        return None
    return ViewOptions(port=port, host=host or "127.0.0.1")

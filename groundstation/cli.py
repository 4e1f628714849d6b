"""`tailbot` command line: one parser, subcommands contributed by the modules that own them.

Each module in COMMAND_MODULES exposes `register(subparsers)`; it adds its parser(s) and sets
`func=handler` where `handler(args) -> int`. `BadInput` anywhere becomes exit code 2 with a
one-line reason on stderr (docs/cli.md); argument errors are one line too (cli_args.Parser, whose
class every sub-parser inherits, and cli_args.harden, which range-checks values at parse time).
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from collections.abc import Sequence

from groundstation.cli_args import Parser, harden
from groundstation.errors import BadInput, CameraError, LinkError

# Modules that contribute subcommands, in `--help` order. Add yours here.
COMMAND_MODULES: list[str] = [
    "groundstation.commands.sim",
    "groundstation.commands.plan",
    "groundstation.commands.run",
    "groundstation.commands.preflight",
    "groundstation.commands.track",
    "groundstation.commands.calibrate",
    "groundstation.commands.scenarios",
    "groundstation.commands.log",
    "groundstation.commands.dialect",
    "groundstation.commands.params",
    "groundstation.commands.keys",
    "groundstation.commands.flash",
    "hil.study.cli",
    "groundstation.commands.view",
]


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="tailbot",
        description="Tailbot: plan, dispatch, track and simulate robot cars that move objects with a chain tail.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return harden(parser)


# Commands with their own parser, reached by their first words (argparse cannot mix an optional
# positional with a sub-command, e.g. `tailbot sim [SCENARIO]` and `tailbot sim vehicle --link URL`).
DIRECT: dict[tuple[str, ...], str] = {("sim", "vehicle"): "hil.cli:vehicle_main", ("sim", "serve"): "hil.cli:serve_main"}


def _ctrl_c_works() -> None:
    """Ctrl-C (SIGINT) ends a command cleanly even when its shell started it with SIGINT ignored.

    Why: a non-interactive shell starts background jobs (`tailbot view RUN &` in a script, a CI step run
    in the background) with SIGINT ignored, and Python then installs no KeyboardInterrupt handler: `tailbot
    view`, `sim serve` and `run` ignored the SIGINT their docs say ends them (measured: a replay server
    started that way did not stop within 20 s of SIGINT; tests/view/test_replay_browser.py in such a CI run)."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def main(argv: Sequence[str] | None = None) -> int:
    if argv is None:                        # the command line (not a test calling main in-process)
        _ctrl_c_works()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        for words, target in DIRECT.items():
            if tuple(argv[: len(words)]) == words:
                mod, fn = target.split(":")
                return int(getattr(importlib.import_module(mod), fn)(argv[len(words):]) or 0)
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:           # argparse: --help (0) or a one-line argument error (2)
            return exc.code if isinstance(exc.code, int) else 2
        return int(args.func(args) or 0)
    except BadInput as exc:
        print(f"tailbot: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except (LinkError, CameraError) as exc:
        print(f"tailbot: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("tailbot: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:                 # output piped into `head` and closed: not an error
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - keeps interpreter shutdown quiet
        except OSError:
            pass
        return 0


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


if __name__ == "__main__":
    sys.exit(main())

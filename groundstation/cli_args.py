"""Argument types and the parser class every `tailbot` command uses.

Why: a bad flag value must fail at parse time with exit 2 and one line naming the flag, the value
and the fix (`tailbot: error: argument --seed: ...`), never later as a numpy traceback, and never
after a run folder was made or minutes of planning were spent. The types here are plain argparse
`type=` callables; `harden(parser)` also fits them onto parsers declared with bare `int`/`float`
(and onto flags whose meaning is the same everywhere: `--seed`, `--plot`, time budgets and
timeouts; `tailbot run --source`), so commands owned by other modules get the same checks.
"""

from __future__ import annotations

import argparse
import math
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from groundstation.errors import BadInput

SEED_MAX = 2**32 - 1          # numpy's SeedSequence / RandomState accept 0..2**32-1


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line (no usage dump) with exit code 2.

    Sub-parsers made with `add_subparsers()` inherit the class, so every command behaves the same.
    The usage is still shown by `--help`."""

    def error(self, message: str) -> NoReturn:
        msg = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {msg} (see `{self.prog} --help`)\n")


# ----------------------------------------------------------------------------------------- numbers


def _number(text: str, kind: type, what: str) -> Any:
    try:
        v = kind(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
    if isinstance(v, float) and not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def integer(text: str) -> int:
    """Any integer (a friendlier message than argparse's `invalid int value`)."""
    return int(_number(text, int, "an integer (e.g. 3)"))


def number(text: str) -> float:
    """Any finite float (`nan` and `inf` are rejected)."""
    return float(_number(text, float, "a number (e.g. 0.5)"))


def int_range(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An integer in lo..hi (either bound may be open)."""
    def check(text: str) -> int:
        v = integer(text)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"{v} is out of range; use {_span(lo, hi)}")
        return v
    check.__name__ = f"integer {_span(lo, hi)}"
    return check


def float_range(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False) -> Callable[[str], float]:
    """A finite float in [lo, hi] ((lo, hi] with lo_open)."""
    def check(text: str) -> float:
        v = number(text)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise argparse.ArgumentTypeError(f"{v:g} is out of range; use a number {'>' if lo_open else '>='} {lo:g}"
                                             + (f" and <= {hi:g}" if hi is not None else ""))
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"{v:g} is out of range; use a number <= {hi:g}")
        return v
    check.__name__ = "number"
    return check


def _span(lo: float | None, hi: float | None) -> str:
    if lo is not None and hi is not None:
        return f"{lo}..{hi}"
    return f">= {lo}" if lo is not None else f"<= {hi}"


seed = int_range(0, SEED_MAX)
seed.__name__ = "seed"
positive_int = int_range(1)
non_negative_int = int_range(0)
positive = float_range(0.0, lo_open=True)
non_negative = float_range(0.0)
def probability(text: str) -> float:
    """A probability 0..1."""
    v = number(text)
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"{v:g} is not a probability; use a number in 0..1 (e.g. 0.2)")
    return v



sysid = int_range(1, 250)


# ------------------------------------------------------------------------------------------- paths


def _writable_dir(d: Path) -> bool:
    return d.is_dir() and os.access(d, os.W_OK | os.X_OK)


def output_file(text: str) -> str:
    """A file to write: its folder must exist and be writable, and it must not be a folder itself."""
    if not text:
        raise argparse.ArgumentTypeError("empty path; give a file name such as plot.png")
    p = Path(text).expanduser()
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; give a file name inside it, e.g. {p / 'out.png'}")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"folder {parent} does not exist; create it first (mkdir -p {parent})")
    if not _writable_dir(parent):
        raise argparse.ArgumentTypeError(f"folder {parent} is not writable; choose another path")
    return text


IMAGE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff", ".webp")


def image_file(text: str) -> str:
    """A plot to write: an output_file whose suffix matplotlib can save (none means PNG)."""
    output_file(text)
    suffix = Path(text).suffix.lower()
    if suffix and suffix not in IMAGE_SUFFIXES:
        raise argparse.ArgumentTypeError(f"cannot write a {suffix} image; use one of {', '.join(IMAGE_SUFFIXES)}")
    return text


def output_dir(text: str) -> str:
    """A run folder: new or empty, under a writable existing ancestor (it is created when the run starts)."""
    if not text:
        raise argparse.ArgumentTypeError("empty path; give a folder name such as runs/try1")
    p = Path(text).expanduser()
    if p.exists():
        if not p.is_dir():
            raise argparse.ArgumentTypeError(f"{text} is a file; give a new or empty folder")
        if any(p.iterdir()):
            raise argparse.ArgumentTypeError(f"{text} is not empty; give a new or empty folder (runs are never "
                                             "overwritten)")
        return text
    anc = p.absolute().parent
    while not anc.exists():
        anc = anc.parent
    if not _writable_dir(anc):
        raise argparse.ArgumentTypeError(f"cannot create {text}: {anc} is not a writable folder; choose another path")
    return text


def existing_file(text: str) -> str:
    p = Path(text).expanduser()
    if not p.is_file():
        raise argparse.ArgumentTypeError(f"{text} does not exist or is not a file; check the path")
    return text


def frame_source(text: str) -> str:
    """A camera source: a camera index, a stream URL (scheme://...), or an existing video file / image folder."""
    if re.fullmatch(r"\d+", text) or re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*://", text):
        return text
    if not Path(text).expanduser().exists():
        raise argparse.ArgumentTypeError(f"{text} does not exist; give a camera index (0), a video file, an image "
                                         "folder or a stream URL (rtsp://..., http://...)")
    return text


def checked_by(fn: Callable[[str], Any], name: str = "value") -> Callable[[str], str]:
    """A type that keeps the text but first runs a parser that raises BadInput (e.g. hil.faults.parse_window)."""
    def check(text: str) -> str:
        try:
            fn(text)
        except BadInput as exc:
            raise argparse.ArgumentTypeError(" ".join(str(exc).split())) from None
        return text
    check.__name__ = name
    return check


# ------------------------------------------------------------------------------------------ harden

# Flags that mean the same in every command, checked wherever they appear.
BY_DEST: dict[str, Callable[[str], Any]] = {
    "seed": seed, "plot": image_file,
    "max_time": positive, "connect_timeout": positive, "wait_timeout": positive, "time_limit": positive,
    "timeout": positive,
}
# Flags checked in one command only (calibration's --source also takes test stand-ins, so not there).
BY_COMMAND: dict[tuple[str, str], Callable[[str], Any]] = {
    ("tailbot run", "source"): frame_source, ("tailbot run", "out"): output_dir,
    ("tailbot calibrate camera", "out"): output_file, ("tailbot calibrate primitives", "out"): output_file,
    ("tailbot sim vehicle", "trace"): output_file, ("tailbot sim vehicle", "publish_poses"): output_file,
}
_BARE = {int: integer, float: number}


def harden(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Fit the checked types onto `parser` and all its sub-parsers (in place); returns it."""
    seen: set[int] = set()

    def walk(p: argparse.ArgumentParser) -> None:
        if id(p) in seen:
            return
        seen.add(id(p))
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sp in action.choices.values():
                    walk(sp)
                continue
            if (p.prog, action.dest) in BY_COMMAND and action.type in (None, str):
                action.type = BY_COMMAND[p.prog, action.dest]
            elif action.dest in BY_DEST and action.type in (None, int, float, str):
                action.type = BY_DEST[action.dest]
            elif action.type in _BARE:
                action.type = _BARE[action.type]  # type: ignore[index]

    walk(parser)
    return parser


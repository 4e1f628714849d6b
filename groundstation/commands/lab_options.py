"""What the lab commands (`tailbot run`, `tailbot preflight`) share: their arguments and input checks.

Why a module of its own: both commands connect to the same cars and camera and refuse the same bad
input, and neither may import the other (no import circle between two commands).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from groundstation.errors import BadInput
from groundstation.preflight import CHECKS, NOT_SKIPPABLE, FrameMeter, Limits
from groundstation.runtime import CameraPoses
from groundstation.runtime.lab import parse_links, signing_key
from groundstation.scenario import Scenario

__all__ = ["add_check_arguments", "add_lab_arguments", "check_numbers", "check_source", "limits", "open_camera",
           "parse_links", "require_tags", "signing_key"]


def add_lab_arguments(p: argparse.ArgumentParser, no_sign_help: str) -> None:
    """SCENARIO, --link, --source, --backend, --key-file, --no-sign: what a lab command connects with."""
    p.add_argument("scenario", help="scenario file or shipped name")
    p.add_argument("--link", action="append", default=[], metavar="ID=URL", required=True,
                   help="a car's link, e.g. r1=/dev/ttyUSB0,57600 or r1=tcp:127.0.0.1:5760 (repeat per car)")
    p.add_argument("--source", required=True, help="camera index, video file, image folder or stream URL")
    p.add_argument("--backend", default="aruco", choices=("aruco", "apriltag"), help="tag detector")
    p.add_argument("--key-file", default=None,
                   help="MAVLink signing key (default ~/.config/tailbot/signing.key when it exists; see `tailbot keys`)")
    p.add_argument("--no-sign", action="store_true", help=no_sign_help)


def add_check_arguments(p: argparse.ArgumentParser) -> None:
    """--skip-check and --camera-fps, the same for `tailbot run` and `tailbot preflight`."""
    names = ", ".join(n for n in CHECKS if n not in NOT_SKIPPABLE)
    p.add_argument("--skip-check", action="append", default=[], metavar="NAME",
                   help=f"skip one preflight check by name (repeat per check; never all at once): {names}")
    p.add_argument("--camera-fps", type=float, default=None,
                   help="the camera's nominal frame rate: the frame_rate check then wants 70%% of it (default: only "
                        "the loop's minimum, 5 Hz)")


def check_numbers(args: argparse.Namespace) -> None:
    for name in ("max_time", "connect_timeout", "tracking_timeout", "camera_fps"):
        v = getattr(args, name, None)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise BadInput(f"--{name.replace('_', '-')} must be a positive number, got {v}")


def open_camera(sc: Scenario, source: str, backend: str, clock: Any) -> tuple[CameraPoses, FrameMeter]:
    """The run's camera path (CameraPoses over the Tracker) with a FrameMeter in front (CameraError)."""
    from groundstation.tracking import Tracker, open_source

    meter = FrameMeter(open_source(source))
    return CameraPoses(meter, Tracker(sc, None, backend=backend), clock), meter


def limits(args: argparse.Namespace) -> Limits:
    return Limits(declared_fps=args.camera_fps) if getattr(args, "camera_fps", None) else Limits()


def require_tags(sc: Scenario, who: str = "tailbot run") -> None:
    """A lab camera sees only what carries a tag: refuse a scenario whose cars or task objects have none."""
    missing = [e.id for e in (*sc.robots, *sc.objects) if e.tag is None]
    if missing:
        raise BadInput(f"{sc.source or sc.name}: {', '.join(missing)} {'has' if len(missing) == 1 else 'have'} no tag, "
                       f"so {who} cannot track {'it' if len(missing) == 1 else 'them'}; add tag = {{ id = N, size = 0.10 }} "
                       "to each (the ids printed on the lab's tags)")


def check_source(spec: str) -> None:
    """A camera index, a URL, or a path that exists (BadInput before any car is touched)."""
    s = str(spec)
    if not (s.isdigit() or "://" in s) and not Path(s).exists():
        raise BadInput(f"--source {s!r}: no such file or folder; give a camera index (0), a video file, an image "
                       "folder or a stream URL (http://..., rtsp://...)")


def warm_up() -> None:
    """Load OpenCV and the MAVLink dialect (seconds on a loaded machine, once per process) before the
    preflight's clock starts: module loading is not what the checks cost."""
    from pymavlink import mavutil

    import groundstation.tracking  # noqa: F401
    from groundstation.fleet.link import dialect_name

    mavutil.set_dialect(dialect_name())

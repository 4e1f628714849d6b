"""`tailbot flash --port PORT [--id N] [--board NAME] [--dry-run]`: put the firmware on a car.

Why: a car runs firmware/ + the runtime part of protocol/ as precompiled .mpy (smaller, faster
to import, no compile RAM on the board), or frozen into its MicroPython image (firmware/manifest.py).
This builds the .mpy bundle with mpy-cross for the board file's architecture (`"arch"`, mpy-cross
-march), adds the board file and a params JSON carrying the car's system id, copies it with mpremote
and then boot-checks it on the board (imports everything, builds the App) so a firmware that does
not fit or fails to import is reported with the MicroPython traceback's last lines.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from groundstation.errors import BadInput, LinkError
from groundstation.fleet.firmware_build import (  # noqa: F401 - the build API, re-exported for callers
    ARCHES,
    BOOT_OK,
    FIRMWARE,
    PROTOCOL,
    ROOT,
    Bundle,
    _tool,
    boards,
    boot_failure,
    build_bundle,
    cached_build,
    compile_tree,
    copy_commands,
    load_board,
    runtime_sources,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("flash", help="compile the firmware with mpy-cross and copy it to a car with mpremote")
    p.add_argument("--port", required=True, help="serial port of the board (e.g. /dev/ttyUSB0), as mpremote takes it")
    p.add_argument("--id", type=int, default=1, help="MAVLink system id for this car, 1..250 (default 1)")
    p.add_argument("--board", default="esp32_pwm", help="board file in firmware/boards/ (default esp32_pwm)")
    p.add_argument("--bundle", default=None, help="build the bundle in this directory (default: a temp dir)")
    p.add_argument("--keep-params", action="store_true", help="do not overwrite the car's stored parameters")
    p.add_argument("--dry-run", action="store_true", help="build the bundle, print it and the commands, copy nothing")
    p.add_argument("--key-file", default=None,
                   help="signing key to provision (default ~/.config/tailbot/signing.key when it exists)")
    p.add_argument("--no-key", action="store_true", help="do not provision a signing key")
    p.add_argument("--no-reset", action="store_true",
                   help="do not soft-reset the board before/after copying (needed for the MicroPython unix port REPL)")
    p.add_argument("--no-check", action="store_true",
                   help="skip the boot check on the board after copying (import + App construction)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    key = _signing_key(args)
    # Everything temporary lives in private (0700) temp dirs removed on every path out; the signing
    # key never goes into a user-visible bundle folder.
    with tempfile.TemporaryDirectory(prefix="tailbot-flash-") as tmp:
        dest = Path(args.bundle) if args.bundle else Path(tmp) / "bundle"
        key_dir = Path(tmp) / "key" if key is not None else None
        bundle = build_bundle(dest, args.id, args.board, keep_params=args.keep_params, key=key, key_dir=key_dir)
        size = sum(bundle.source(f).stat().st_size for f in bundle.files)
        mpremote = "mpremote" if args.dry_run else _tool("mpremote")
        cmds = copy_commands(bundle, args.port, mpremote, reset=not args.no_reset, check=not args.no_check)
        where = bundle.path if args.bundle else "(temporary; --bundle DIR keeps it)"
        print(f"bundle {where}: {len(bundle.files)} files, {size} bytes (board {args.board}, sysid {args.id})",
              file=sys.stderr)
        if args.dry_run:
            for f in bundle.files:
                print(f"  {f}")
            for c in cmds:
                print(" ".join(_quote(a) for a in c))
            return 0
        for c in cmds:
            r = subprocess.run(c, capture_output=True, text=True)
            out = r.stdout + r.stderr
            sys.stderr.write(out)
            if r.returncode != 0 or (not args.no_check and BOOT_OK not in out):
                failure = boot_failure(out)
                if failure and "ImportError" in failure and load_board(args.board).get("code") == "frozen":
                    failure += ("; board file says \"code\": \"frozen\": flash the MicroPython image built with "
                                "firmware/manifest.py first")
                if failure:
                    raise LinkError(f"the firmware failed its boot check on {args.port}: {failure}")
                if r.returncode == 0:
                    raise LinkError(f"the boot check on {args.port} printed no result; run `mpremote connect "
                                    f"{args.port} exec 'import bootcheck; bootcheck.run()'` to see why")
                raise LinkError(f"mpremote failed (exit {r.returncode}) talking to {args.port}; check the port and "
                                "that no other program (e.g. a serial console) holds it")
    print(f"flashed car {args.id} on {args.port}", file=sys.stderr)
    return 0


def _signing_key(args: argparse.Namespace) -> bytes | None:
    """The lab's signing key to provision (default ~/.config/tailbot/signing.key when it exists)."""
    from groundstation.commands.keys import DEFAULT_KEY
    from groundstation.fleet.link import read_key_file

    if args.no_key:
        return None
    path = Path(args.key_file).expanduser() if args.key_file else DEFAULT_KEY.expanduser()
    if not path.exists():
        if args.key_file:
            raise BadInput(f"--key-file {path} does not exist; create one with `tailbot keys new --key-file {path}`")
        print("tailbot flash: no signing key (run `tailbot keys new` to make one); this car will accept unsigned "
              "commands", file=sys.stderr)
        return None
    return read_key_file(path)


def _quote(a: str) -> str:
    import shlex

    return shlex.quote(a)

"""`tailbot flash --port PORT [--id N] [--board NAME] [--dry-run]`: put the firmware on a car.

Why: a car runs firmware/ + the runtime part of protocol/ as precompiled .mpy (smaller, faster
to import, no compile RAM on the board). This builds that bundle with mpy-cross, adds the board
file and a params JSON carrying the car's system id, and copies it with mpremote.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from groundstation.errors import BadInput, LinkError
from protocol.build import BUILD_FILE, PROTOCOL_RUNTIME, build_identity

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
PROTOCOL = ROOT / "protocol"
# PROTOCOL_RUNTIME: the protocol/ modules the firmware imports at run time (protocol/build.py)
SOURCE_KEEP = ("main.py",)     # MicroPython runs main.py from source at boot


@dataclass(frozen=True)
class Bundle:
    """A built bundle: its directory and the files in it (relative paths), in copy order."""

    path: Path
    files: tuple[str, ...]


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
    p.set_defaults(func=run)


def boards() -> list[str]:
    return sorted(p.stem for p in (FIRMWARE / "boards").glob("*.json"))


def _tool(name: str) -> str:
    cand = Path(sys.executable).parent / name
    if cand.exists():
        return str(cand)
    found = shutil.which(name)
    if found is None:
        raise BadInput(f"{name} not found: install it with `pip install {name}` (it is in tailbot's dependencies)")
    return found


def runtime_sources() -> list[tuple[Path, str]]:
    """(source file, bundle path) for everything the board needs at run time."""
    out: list[tuple[Path, str]] = []
    for src in sorted(FIRMWARE.rglob("*.py")):
        rel = src.relative_to(FIRMWARE).as_posix()
        if "__pycache__" in rel:
            continue
        out.append((src, rel))
    for name in PROTOCOL_RUNTIME:
        src = PROTOCOL / name
        if not src.exists():
            raise BadInput(f"protocol/{name} is missing; regenerate with `python -m protocol.generate`")
        out.append((src, "protocol/" + name))
    return out


def build_bundle(dest: Path, sysid: int, board: str, keep_params: bool = False, mpy_cross: str | None = None,
                 key: bytes | None = None) -> Bundle:
    """Compile every runtime module to .mpy under dest; write board.json, data/build.json (the build
    identity the car reports in AUTOPILOT_VERSION), data/params.json and, with a signing key,
    data/signing.key (provisioned over USB here, never over the radio)."""
    if not 1 <= sysid <= 250:
        raise BadInput(f"--id must be 1..250 (a MAVLink system id), got {sysid}")
    board_file = FIRMWARE / "boards" / f"{board}.json"
    if not board_file.exists():
        raise BadInput(f"unknown board {board!r}: choose one of {', '.join(boards())} (files in firmware/boards/)")
    try:
        board_cfg = json.loads(board_file.read_text())
    except ValueError as exc:
        raise BadInput(f"{board_file}: not valid JSON ({exc}); fix the board file") from None
    exe = mpy_cross or _tool("mpy-cross")
    dest.mkdir(parents=True, exist_ok=True)
    files: list[str] = []
    for src, rel in runtime_sources():
        if rel in SOURCE_KEEP:
            out_rel = rel
            (dest / out_rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dest / out_rel)
        else:
            out_rel = rel[:-3] + ".mpy"
            out = dest / out_rel
            out.parent.mkdir(parents=True, exist_ok=True)
            r = subprocess.run([exe, "-o", str(out), "-s", rel, str(src)], capture_output=True, text=True)
            if r.returncode != 0:
                raise BadInput(f"mpy-cross failed on {src.relative_to(ROOT)}: {r.stderr.strip() or r.stdout.strip()}")
        files.append(out_rel)
    (dest / "board.json").write_text(json.dumps(board_cfg))
    files.append("board.json")
    data = dest / board_cfg.get("data", "/data").strip("/")
    data.mkdir(parents=True, exist_ok=True)
    (data / BUILD_FILE).write_text(json.dumps(build_identity(ROOT).to_json()))
    files.append((data / BUILD_FILE).relative_to(dest).as_posix())
    if not keep_params:
        data = dest / board_cfg.get("data", "/data").strip("/")
        data.mkdir(parents=True, exist_ok=True)
        (data / "params.json").write_text(json.dumps({"SYSID_THISMAV": sysid}))
        files.append((data / "params.json").relative_to(dest).as_posix())
    if key is not None:
        data = dest / board_cfg.get("data", "/data").strip("/")
        data.mkdir(parents=True, exist_ok=True)
        kf = data / "signing.key"
        kf.write_text(key.hex() + "\n")
        kf.chmod(0o600)
        files.append(kf.relative_to(dest).as_posix())
    return Bundle(dest, tuple(files))


def copy_commands(bundle: Bundle, port: str, mpremote: str = "mpremote", reset: bool = True) -> list[list[str]]:
    """One mpremote invocation: make the directories, copy every file, soft-reset the board.

    Paths are relative to the board's working directory (the filesystem root after boot)."""
    cmd = [mpremote, "connect", port]
    if not reset:
        cmd.append("resume")
    dirs = sorted({str(Path(f).parent.as_posix()) for f in bundle.files if "/" in f})
    for d in dirs:
        cmd += ["+", "exec", f"import os\ntry:\n os.mkdir('{d}')\nexcept OSError:\n pass"]
    for f in bundle.files:
        cmd += ["+", "fs", "cp", str(bundle.path / f), ":" + f]
    if reset:
        cmd += ["+", "soft-reset"]
    return [cmd]


def run(args: argparse.Namespace) -> int:
    dest = Path(args.bundle) if args.bundle else Path(tempfile.mkdtemp(prefix="tailbot-flash-"))
    key = _signing_key(args)
    bundle = build_bundle(dest, args.id, args.board, keep_params=args.keep_params, key=key)
    size = sum((bundle.path / f).stat().st_size for f in bundle.files)
    mpremote = "mpremote" if args.dry_run else _tool("mpremote")
    cmds = copy_commands(bundle, args.port, mpremote, reset=not args.no_reset)
    print(f"bundle {bundle.path}: {len(bundle.files)} files, {size} bytes (board {args.board}, sysid {args.id})",
          file=sys.stderr)
    if args.dry_run:
        for f in bundle.files:
            print(f"  {f}")
        for c in cmds:
            print(" ".join(_quote(a) for a in c))
        return 0
    for c in cmds:
        r = subprocess.run(c)
        if r.returncode != 0:
            raise LinkError(f"mpremote failed (exit {r.returncode}) talking to {args.port}; check the port and that "
                            "no other program (e.g. a serial console) holds it")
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

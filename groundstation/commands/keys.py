"""`tailbot keys new|show|provision`: the MAVLink 2 signing key shared by the ground station and cars.

The key is 32 random bytes from `secrets`, stored as 64 hex digits in ~/.config/tailbot/signing.key
(or --key-file) with mode 0600. `show` prints a fingerprint, never the key. `provision` copies it to
a car over USB with mpremote as `signing.key` in the board's data dir (the root of its filesystem),
which is where firmware/link.py loads it from at boot.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import secrets
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

from groundstation.errors import BadInput, LinkError
from groundstation.fleet.link import DEFAULT_KEY, read_key_file  # one definition of the lab key path

BOARD_KEY = "signing.key"


def fingerprint(key: bytes) -> str:
    """SHA-256 of the key, first 8 bytes, as colon-separated hex (safe to show and compare)."""
    return ":".join(f"{b:02x}" for b in hashlib.sha256(b"tailbot-key:" + key).digest()[:8])


def new_key(path: Path, force: bool = False) -> bytes:
    path = path.expanduser()
    if path.exists() and not force:
        raise BadInput(f"{path} already exists; use --force to replace it (cars keep the old key until re-provisioned)")
    key = secrets.token_bytes(32)
    try:
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".signing-")
    except OSError as exc:
        raise BadInput(f"cannot write {path}: {exc.strerror}; choose another --key-file") from None
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, key.hex().encode() + b"\n")
    finally:
        os.close(fd)
    os.replace(tmp, path)
    return key


def check_permissions(path: Path) -> None:
    mode = stat.S_IMODE(path.expanduser().stat().st_mode)
    if mode & 0o077:
        raise BadInput(f"{path} is readable by others (mode {mode:o}); run `chmod 600 {path}`")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("keys", help="make, show (fingerprint) or provision the MAVLink signing key")
    ks = p.add_subparsers(dest="keys_action", metavar="ACTION")
    ks.required = True
    for name, text in (("new", "make a new 32-byte key"), ("show", "print the key's fingerprint"),
                       ("provision", "copy the key to a car over USB (mpremote)")):
        q = ks.add_parser(name, help=text)
        q.add_argument("--key-file", default=str(DEFAULT_KEY), help=f"key file (default {DEFAULT_KEY})")
        if name == "new":
            q.add_argument("--force", action="store_true", help="replace an existing key")
        if name == "provision":
            q.add_argument("--port", required=True, help="the car's USB serial port, e.g. /dev/ttyACM0")
            q.add_argument("--dest", default=":" + BOARD_KEY, help=f"path on the board (default :{BOARD_KEY})")
        q.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    path = Path(args.key_file).expanduser()
    if args.keys_action == "new":
        key = new_key(path, args.force)
        print(f"new signing key {path} fingerprint {fingerprint(key)}")
        return 0
    key = read_key_file(path)
    check_permissions(path)
    if args.keys_action == "show":
        print(f"{path} fingerprint {fingerprint(key)}")
        return 0
    return provision(key, args.port, args.dest)


def provision(key: bytes, port: str, dest: str) -> int:
    if not (os.path.exists(port) or port.startswith(("COM", "id:", "port:"))):
        raise BadInput(f"serial port {port} does not exist; plug the car in over USB or fix --port")
    exe = shutil.which("mpremote") or str(Path(sys.executable).parent / "mpremote")
    if not Path(exe).exists() and shutil.which(exe) is None:
        raise BadInput("mpremote not found; install it with `pip install mpremote`")
    with tempfile.TemporaryDirectory() as tmp:
        local = Path(tmp) / BOARD_KEY
        local.write_bytes(key.hex().encode() + b"\n")
        os.chmod(local, 0o600)
        try:
            r = subprocess.run([exe, "connect", port, "fs", "cp", str(local), dest],
                               capture_output=True, text=True, timeout=60)
        except subprocess.TimeoutExpired:
            raise LinkError(f"mpremote did not finish within 60 s on {port}; check that no other program holds "
                            "the port, then retry") from None
    if r.returncode != 0:
        why = (r.stderr or r.stdout).strip().splitlines()
        raise BadInput(f"mpremote could not write the key to {port}: {why[-1] if why else 'exit ' + str(r.returncode)}")
    print(f"provisioned key {fingerprint(key)} to {port} as {dest}; reboot the car to use it")
    return 0

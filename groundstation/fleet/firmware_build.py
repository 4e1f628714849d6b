"""Building the car's firmware bundle: mpy-cross per board, board files, boot-check output parsing.

Why a module of its own (below the commands layer): `tailbot flash` copies this bundle onto a board
and the HIL runs the very same build (hil/firmware_runner.py), so CI boots what a car boots.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from groundstation.errors import BadInput
from protocol.build import BUILD_FILE, PROTOCOL_RUNTIME, build_identity

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
PROTOCOL = ROOT / "protocol"
# protocol/ modules the firmware imports at run time (messages.py, generate.py, dialect.py are ground-side)
SOURCE_KEEP = ("main.py",)     # MicroPython runs main.py from source at boot
BUILD_ONLY = ("manifest.py",)  # the frozen-image manifest: read by MicroPython's build, not run on the car
# mpy-cross -march values (MicroPython 1.22+); "arch" in a board file must be one of these.
ARCHES = ("x86", "x64", "armv6", "armv6m", "armv7m", "armv7em", "armv7emsp", "armv7emdp", "xtensa", "xtensawin",
          "rv32imc", "rv64imc")
BOOT_OK = "TAILBOT BOOTCHECK OK"
BOOT_LINES = 4


@dataclass(frozen=True)
class Bundle:
    """A built bundle: its directory and the files in it (relative paths), in copy order."""

    path: Path
    files: tuple[str, ...]
    sources: dict[str, Path] | None = None     # files kept outside path (the signing key's private dir)

    def source(self, f: str) -> Path:
        """Where bundle file f (its path on the board) is on this machine."""
        if self.sources and f in self.sources:
            return self.sources[f]
        return self.path / f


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
        if "__pycache__" in rel or rel in BUILD_ONLY:
            continue
        out.append((src, rel))
    for name in PROTOCOL_RUNTIME:
        src = PROTOCOL / name
        if not src.exists():
            raise BadInput(f"protocol/{name} is missing; regenerate with `python -m protocol.generate`")
        out.append((src, "protocol/" + name))
    return out


def load_board(board: str) -> dict:
    """firmware/boards/BOARD.json, checked: a JSON object with a known "arch" when it has one."""
    board_file = FIRMWARE / "boards" / f"{board}.json"
    if not board_file.exists():
        raise BadInput(f"unknown board {board!r}: choose one of {', '.join(boards())} (files in firmware/boards/)")
    try:
        cfg = json.loads(board_file.read_text())
    except ValueError as exc:
        raise BadInput(f"{board_file}: not valid JSON ({exc}); fix the board file") from None
    if not isinstance(cfg, dict):
        raise BadInput(f"{board_file}: must hold a JSON object")
    code = cfg.get("code", "files")
    if code not in ("files", "frozen"):
        raise BadInput(f"{board_file}: \"code\" must be \"files\" (.mpy copied by tailbot flash) or \"frozen\" "
                       f"(in the board's image, firmware/manifest.py), got {code!r}")
    arch = cfg.get("arch")
    if arch is not None and arch not in ARCHES:
        raise BadInput(f"{board_file}: \"arch\" {arch!r} is not an mpy-cross -march value; use one of "
                       f"{', '.join(ARCHES)}")
    return cfg


def compile_tree(dest: Path, march: str | None = None, mpy_cross: str | None = None,
                 board_files: bool = False, frozen: bool = False) -> list[str]:
    """Every runtime module as .mpy under dest (main.py as source); with board_files, firmware/boards/*.json
    too (for `--board NAME` lookups, as the HIL runs it); with frozen (the modules are in the board's
    image, firmware/manifest.py), main.py only. Returns the written paths, relative to dest."""
    exe = mpy_cross or _tool("mpy-cross")
    files: list[str] = []
    for src, rel in runtime_sources():
        if frozen and rel not in SOURCE_KEEP:
            continue
        if rel in SOURCE_KEEP:
            out_rel = rel
            (dest / out_rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dest / out_rel)
        else:
            out_rel = rel[:-3] + ".mpy"
            out = dest / out_rel
            out.parent.mkdir(parents=True, exist_ok=True)
            cmd = [exe, "-o", str(out), "-s", rel] + ([f"-march={march}"] if march else []) + [str(src)]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                raise BadInput(f"mpy-cross failed on {src.relative_to(ROOT)}: {r.stderr.strip() or r.stdout.strip()}")
        files.append(out_rel)
    if board_files:
        for bf in sorted((FIRMWARE / "boards").glob("*.json")):
            shutil.copyfile(bf, dest / "boards" / bf.name)
            files.append("boards/" + bf.name)
    return files


def cached_build() -> Path:
    """The firmware compiled for the unix port (board files included), cached by a hash of the sources
    and the mpy-cross version under $TAILBOT_CACHE (default ~/.cache/tailbot, else the temp dir)."""
    exe = _tool("mpy-cross")
    h = hashlib.sha256()
    h.update(subprocess.run([exe, "--version"], capture_output=True, text=True).stdout.encode())
    for src, rel in runtime_sources():
        h.update(rel.encode() + b"\0" + src.read_bytes())
    for bf in sorted((FIRMWARE / "boards").glob("*.json")):
        h.update(bf.name.encode() + b"\0" + bf.read_bytes())
    name = "fw-" + h.hexdigest()[:16]
    env = os.environ.get("TAILBOT_CACHE")
    xdg = os.environ.get("XDG_CACHE_HOME")
    bases = [Path(env) if env else (Path(xdg) if xdg else Path.home() / ".cache") / "tailbot",
             Path(tempfile.gettempdir()) / f"tailbot-cache-{os.getuid()}"]
    for base in bases:
        final = base / name
        if (final / "main.py").exists():
            return final
        try:
            base.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=name + ".", dir=base))
        except OSError:
            continue
        try:
            compile_tree(tmp, mpy_cross=exe, board_files=True)
            try:
                os.replace(tmp, final)
            except OSError:          # another process finished the same build first
                shutil.rmtree(tmp, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        if (final / "main.py").exists():
            return final
    raise BadInput(f"cannot write the firmware build cache under {bases[0]} or {bases[1]}; set TAILBOT_CACHE "
                   "to a writable folder")


def build_bundle(dest: Path, sysid: int, board: str, keep_params: bool = False, mpy_cross: str | None = None,
                 key: bytes | None = None, key_dir: Path | None = None) -> Bundle:
    """Compile every runtime module to .mpy under dest (for the board's "arch"); write board.json,
    data/params.json and, with a signing key, data/signing.key (provisioned over USB here, never
    over the radio). The key file is written under key_dir (a private temp dir the caller removes)
    when given, else under dest; Bundle.files names it by its path on the board either way."""
    if not 1 <= sysid <= 250:
        raise BadInput(f"--id must be 1..250 (a MAVLink system id), got {sysid}")
    board_cfg = load_board(board)
    dest.mkdir(parents=True, exist_ok=True)
    files = compile_tree(dest, board_cfg.get("arch"), mpy_cross, frozen=board_cfg.get("code") == "frozen")
    (dest / "board.json").write_text(json.dumps(board_cfg))
    files.append("board.json")
    data_rel = board_cfg.get("data", "/data").strip("/")
    ident = dest / data_rel           # the build identity the car reports in AUTOPILOT_VERSION (preflight)
    ident.mkdir(parents=True, exist_ok=True)
    (ident / BUILD_FILE).write_text(json.dumps(build_identity(ROOT).to_json()))
    files.append((ident / BUILD_FILE).relative_to(dest).as_posix())
    if not keep_params:
        data = dest / data_rel
        data.mkdir(parents=True, exist_ok=True)
        (data / "params.json").write_text(json.dumps({"SYSID_THISMAV": sysid}))
        files.append((data / "params.json").relative_to(dest).as_posix())
    sources: dict[str, Path] = {}
    if key is not None:
        root = key_dir if key_dir is not None else dest
        data = root / data_rel
        data.mkdir(parents=True, exist_ok=True, mode=0o700)
        kf = data / "signing.key"
        fd = os.open(kf, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(key.hex() + "\n")
        rel = f"{data_rel}/signing.key" if data_rel else "signing.key"
        files.append(rel)
        if key_dir is not None:
            sources[rel] = kf
    return Bundle(dest, tuple(files), sources)


def copy_commands(bundle: Bundle, port: str, mpremote: str = "mpremote", reset: bool = True,
                  check: bool = False) -> list[list[str]]:
    """One mpremote invocation: make the directories, copy every file, (boot-check,) soft-reset the board.

    Paths are relative to the board's working directory (the filesystem root after boot). The boot
    check runs firmware/bootcheck.py on the board: every module imported and the App built on a null
    HAL, which prints BOOT_OK and the heap figures, or a traceback (mpremote then stops, exit 1)."""
    cmd = [mpremote, "connect", port]
    if not reset:
        cmd.append("resume")
    dirs = sorted({str(Path(f).parent.as_posix()) for f in bundle.files if "/" in f})
    for d in dirs:
        cmd += ["+", "exec", f"import os\ntry:\n os.mkdir('{d}')\nexcept OSError:\n pass"]
    for f in bundle.files:
        cmd += ["+", "fs", "cp", str(bundle.source(f)), ":" + f]
    if check:
        cmd += ["+", "exec", "import bootcheck\nbootcheck.run()"]
    if reset:
        cmd += ["+", "soft-reset"]
    return [cmd]


def boot_failure(output: str) -> str | None:
    """The last lines of a MicroPython traceback in mpremote's output, with a hint for MemoryError."""
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    if not any(ln.startswith("Traceback") for ln in lines):
        return None
    start = max(i for i, ln in enumerate(lines) if ln.startswith("Traceback"))
    tb = lines[start + 1:]
    err = next((ln for ln in reversed(tb) if not ln.startswith("File ")), tb[-1] if tb else "?")
    hint = ""
    if err.startswith("MemoryError"):
        hint = ("; the firmware does not fit the board's heap: freeze it into the MicroPython image "
                "(firmware/manifest.py) or use a board with more RAM")
    return f"{err}{hint} (traceback: {' | '.join(tb[-BOOT_LINES:])})"



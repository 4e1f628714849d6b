"""The firmware fits the boards it names: declared heaps, the HIL running at them, the frozen-build
manifest, the const() copies of the dialect, and boot failures reported with the traceback."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.commands import flash
from hil.firmware_runner import FirmwareError, FirmwareProcess, board_heap, interpreter, parse_heap
from protocol import messages

ROOT = Path(__file__).resolve().parent.parent.parent
FIRMWARE = ROOT / "firmware"
BOARDS = sorted(p.stem for p in (FIRMWARE / "boards").glob("*.json"))
# 64-bit unix port heap per byte of a 32-bit board's heap for the same .mpy firmware: live heap after
# boot measured with gc.mem_alloc() on the unix port built 64-bit and -m32 (firmware/README.md).
UNIX64_PER_32BIT = 1.5


def _board(name: str) -> dict:
    return json.loads((FIRMWARE / "boards" / f"{name}.json").read_text())


@pytest.mark.parametrize("name", BOARDS)
def test_every_board_declares_its_heap_arch_and_code(name: str) -> None:
    cfg = _board(name)
    assert parse_heap(cfg["heap"]) >= 16 * 1024, cfg
    assert cfg["arch"] in flash.ARCHES
    assert cfg["code"] in ("files", "frozen")


def test_the_hil_heap_is_no_looser_than_the_smallest_32bit_board() -> None:
    """CI fails when the firmware outgrows a board: the sim board's unix-port heap is at most the
    smallest ESP32 heap converted to the 64-bit unix port."""
    sim = parse_heap(board_heap("sim"))
    boards = [parse_heap(_board(b)["heap"]) for b in BOARDS if _board(b)["backend"] != "sim"]
    assert boards and sim <= UNIX64_PER_32BIT * min(boards), (sim, boards)
    assert sim <= 128 * 1024


def test_the_runner_uses_the_board_heap_unless_overridden() -> None:
    exe = interpreter("micropython")
    assert exe[1:] == ["-X", "heapsize=%d" % parse_heap(board_heap("sim"))]
    assert interpreter("micropython", "96k")[-1] == "heapsize=98304"
    assert interpreter("cpython")[-1] == "-u"
    for bad in ("12q", "k", "-5k", "1k"):
        with pytest.raises(ValueError, match="is not a size like 128k"):
            parse_heap(bad)
    with pytest.raises(ValueError, match="is not a size"):
        FirmwareProcess(1, "/tmp/x", heap="lots")


# ---- dialect constants: the firmware's const() copies must match protocol/messages.py --------------
_CONST = re.compile(r"^(_?)([A-Z][A-Z0-9_]*) = const\((-?\d+|0x[0-9A-Fa-f]+)\)", re.M)
_PREFIXES = ("", "TAILBOT_SCRIPT_", "TAILBOT_")
_LOCAL = {"COMPID": messages.MAV_COMP_ID_AUTOPILOT1}


def _dialect_value(name: str) -> int | None:
    if name.startswith("ID_") and name[3:] in messages.IDS:
        return messages.IDS[name[3:]]
    if name in _LOCAL:
        return _LOCAL[name]
    for pre in _PREFIXES:
        if hasattr(messages, pre + name):
            return getattr(messages, pre + name)
    if name == "HEADER" or name in ("LINE", "ARC", "STRIKE", "WIND", "UNWIND", "DOCK", "SPLIT", "PAIR", "HOLD", "HOOK"):
        return getattr(messages, "TAILBOT_SEG_" + name)
    return None


@pytest.mark.parametrize("path", ["firmware/app.py", "firmware/link.py", "firmware/executor.py",
                                  "firmware/failsafe.py", "protocol/script.py"])
def test_const_copies_of_the_dialect_match_messages_py(path: str) -> None:
    text = (ROOT / path).read_text()
    found = 0
    for _under, name, value in _CONST.findall(text):
        want = _dialect_value(name)
        assert want is not None, f"{path}: {name} = const({value}) is not a dialect name; name it after one"
        assert int(value, 0) == want, f"{path}: {name} = const({value}) but protocol/messages.py says {want}"
        found += 1
    assert found >= 8
    assert "import messages" not in text and "protocol.messages" not in text.replace("protocol/messages", ""), \
        f"{path} imports protocol.messages (the car keeps its constants as const())"


def test_firmware_imports_no_ground_only_protocol_module() -> None:
    from protocol.build import PROTOCOL_RUNTIME

    bundled = {n.removesuffix(".py") for n in PROTOCOL_RUNTIME} - {"__init__"}
    for path in sorted(FIRMWARE.rglob("*.py")) + [ROOT / "protocol" / "codec.py", ROOT / "protocol" / "script.py"]:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module == "protocol":
                names = [a.name for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name.split(".", 1)[1] for a in node.names if a.name.startswith("protocol.")]
            for n in names:
                assert n in bundled, f"{path.name}: imports protocol.{n} (not in the car's bundle)"


# ---- frozen build: firmware/manifest.py --------------------------------------------------------------
def _manifest_files() -> set[str]:
    """Paths (relative to the repo) that firmware/manifest.py freezes, read the way MicroPython's
    tools/manifestfile.py does: the manifest is Python calling module()/package()."""
    out: set[str] = set()
    here = FIRMWARE

    def module(path: str, base_path: str = ".", opt: int | None = None) -> None:
        out.add((here / base_path / path).resolve().relative_to(ROOT).as_posix())

    def package(path: str, files: tuple[str, ...] | None = None, base_path: str = ".", opt: int | None = None) -> None:
        root = here / base_path / path
        names = files if files is not None else [p.relative_to(root).as_posix() for p in root.rglob("*.py")]
        for f in names:
            assert (root / f).exists(), f"manifest names {path}/{f}, which does not exist"
            out.add((root / f).resolve().relative_to(ROOT).as_posix())

    def include(path: str, **kw: object) -> None:
        raise AssertionError("firmware/manifest.py must not include other manifests (board-specific)")

    exec(compile((FIRMWARE / "manifest.py").read_text(), "manifest.py", "exec"),
         {"module": module, "package": package, "include": include})
    return out


def _module_file(name: str) -> Path | None:
    for base in (FIRMWARE, ROOT):
        for cand in (base / (name.replace(".", "/") + ".py"), base / name.replace(".", "/") / "__init__.py"):
            if cand.exists():
                return cand
    return None


def _imports_of(path: Path) -> set[str]:
    """Firmware/protocol modules path imports (statically, at any depth in the file)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in out if _module_file(m) is not None}


def _closure(board: str) -> set[str]:
    """Every module main.py imports for this board: its own imports, the board's HAL backend (which
    hal.make imports by name) and whatever those import."""
    sys.path.insert(0, str(FIRMWARE))
    try:
        hal_src = (FIRMWARE / "hal" / "__init__.py").read_text()
    finally:
        sys.path.pop(0)
    backends = dict(re.findall(r'"(\w+)": "(hal\.\w+)"', hal_src))
    todo = [FIRMWARE / "main.py", _module_file(backends[_board(board)["backend"]])]
    seen: set[Path] = set()
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        for m in _imports_of(p):
            f = _module_file(m)
            if f is not None and f not in seen:
                todo.append(f)
            if "." in m:     # a package's __init__ runs first
                pkg = _module_file(m.rsplit(".", 1)[0])
                if pkg is not None and pkg not in seen:
                    todo.append(pkg)
    return {p.relative_to(ROOT).as_posix() for p in seen} - {"firmware/main.py"}


@pytest.mark.parametrize("board", BOARDS)
def test_manifest_lists_every_module_the_firmware_imports_on_each_board(board: str) -> None:
    frozen = _manifest_files()
    need = _closure(board)
    assert "firmware/app.py" in need and "protocol/codec.py" in need and "protocol/wire.py" in need
    missing = sorted(need - frozen)
    assert not missing, f"firmware/manifest.py does not freeze {missing} (imported on board {board})"
    assert "firmware/main.py" not in frozen    # main.py stays a file: it is what the board runs at boot


@pytest.mark.micropython
def test_manifest_covers_what_the_sim_board_really_loads(micropython: str, tmp_path: Path) -> None:
    """Dynamic check: after booting under MicroPython, every loaded firmware module is in the manifest."""
    code = ("import sys; sys.path.insert(0, %r); sys.path.insert(0, %r)\n"
            "import boards, hal\nfrom app import App\n"
            "a = App(hal.make(boards.load('sim', %r), %r), 1)\n"
            "print('MODS', ' '.join(sorted(sys.modules)))") % (str(ROOT), str(FIRMWARE), str(FIRMWARE),
                                                                  str(tmp_path / "d"))
    r = subprocess.run([micropython, "-c", code], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stdout + r.stderr
    mods = r.stdout.split("MODS ", 1)[1].split()
    frozen = _manifest_files()
    ours = [m for m in mods if _module_file(m) is not None]
    assert "app" in ours and "protocol.codec" in ours
    for m in ours:
        assert _module_file(m).relative_to(ROOT).as_posix() in frozen, m
    assert "protocol.messages" not in mods      # the car does not load the ground station's constants


# ---- boot failures: the MicroPython traceback reaches the user ---------------------------------------
@pytest.mark.micropython
def test_a_firmware_that_does_not_fit_fails_at_boot_with_the_micropython_error(micropython: str,
                                                                                tmp_path: Path) -> None:
    fw = FirmwareProcess(1, tmp_path / "d", heap="40k")
    with pytest.raises(FirmwareError) as exc:
        fw.start()
    msg = str(exc.value)
    assert "failed at boot (heap 40k)" in msg
    assert "MemoryError: memory allocation failed" in msg and "does not fit this heap" in msg
    head, tb = msg.split("; traceback: ", 1)
    assert tb.startswith("File ") and "line" in tb          # the traceback's last lines, not its header
    assert "Traceback (most recent call last)" not in msg
    assert fw.proc is None


@pytest.mark.micropython
def test_a_bad_board_file_fails_at_boot_with_the_reason(micropython: str, tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"backend": "nope", "data": "d", "heap": "128k"}))
    fw = FirmwareProcess(1, tmp_path / "d", board=str(bad))
    with pytest.raises(FirmwareError, match=r"unknown HAL backend 'nope'"):
        fw.start()


@pytest.mark.micropython
def test_the_firmware_boots_and_runs_at_the_declared_board_heap(micropython: str, tmp_path: Path) -> None:
    fw = FirmwareProcess(2, tmp_path / "d")
    hello = fw.start()
    try:
        assert hello["sysid"] == 2 and fw.heap_bytes == parse_heap(board_heap("sim"))
        for k in range(300):
            fw.tick(k * 10000, {"odo": 0.0, "gyro": 0.0, "hall": 0}, b"")
    finally:
        fw.close()
    rep = fw.heap_report
    assert rep is not None and 0 < rep["boot"] <= rep["peak"] and rep["live"] <= rep["peak"] < fw.heap_bytes
    assert rep["live"] + rep["free"] <= fw.heap_bytes


def test_cli_heap_flags_reject_bad_sizes(capsys: pytest.CaptureFixture[str]) -> None:
    from groundstation.cli import main

    assert main(["sim", "--heap", "12q", "--no-camera"]) == 2
    assert "--heap" in capsys.readouterr().err
    r = subprocess.run([sys.executable, "-m", "groundstation.cli", "sim", "vehicle", "--link", "tcpin:127.0.0.1:1",
                        "--heap", "huge"], capture_output=True, text=True, cwd=str(ROOT), timeout=60)
    assert r.returncode == 2 and "--heap" in r.stderr and "128k" in r.stderr

"""`tailbot flash`: the mpy-cross bundle (runtime files only) and the mpremote commands."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.cli import main as cli_main
from groundstation.commands import flash

ROOT = Path(__file__).resolve().parent.parent.parent


def test_bundle_has_every_runtime_module_compiled(tmp_path: Path) -> None:
    b = flash.build_bundle(tmp_path / "b", 7, "esp32_can")
    files = set(b.files)
    for f in ("main.py", "app.mpy", "link.mpy", "executor.mpy", "control.mpy", "failsafe.mpy", "params.mpy",
              "hal/__init__.mpy", "hal/machine_backend.mpy", "hal/can_backend.mpy", "hal/sim_backend.mpy",
              "boards/__init__.mpy", "protocol/codec.mpy", "protocol/wire.mpy", "protocol/script.mpy", "bootcheck.mpy",
              "board.json", "data/params.json"):
        assert f in files, f
    assert not any(f.endswith(".xml") or "generate" in f or "dialect" in f or "messages" in f or "manifest" in f
                   for f in files)
    for f in files:
        if f.endswith(".mpy"):
            head = (b.path / f).read_bytes()[:2]
            assert head[0] == ord("M") and head[1] == 6, (f, head)
    assert json.loads((b.path / "data/params.json").read_text()) == {"SYSID_THISMAV": 7}
    assert json.loads((b.path / "board.json").read_text())["backend"] == "can"


@pytest.mark.micropython
def test_bundle_imports_under_micropython(micropython: str, tmp_path: Path) -> None:
    """The compiled bundle (no .py except main.py) imports and runs a sim tick under MicroPython."""
    b = flash.build_bundle(tmp_path / "b", 3, "sim")
    code = ("import sys; sys.path.insert(0, '%s'); import hal, app; "
            "h = hal.make({'backend': 'sim'}, '%s'); a = app.App(h, None); print('SYSID', a.sysid)") % (
        b.path, b.path / "data")
    r = subprocess.run([micropython, "-c", code], capture_output=True, text=True, timeout=30, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "SYSID 3" in r.stdout


def test_dry_run_prints_bundle_and_commands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli_main(["flash", "--port", "/dev/ttyUSB7", "--id", "4", "--bundle", str(tmp_path / "x"), "--dry-run"])
    out = capsys.readouterr()
    assert rc == 0
    assert "mpremote connect /dev/ttyUSB7" in out.out
    assert ":protocol/codec.mpy" in out.out and "soft-reset" in out.out
    assert "sysid 4" in out.err
    assert not any(p.suffix == ".py" and p.name != "main.py" for p in (tmp_path / "x").rglob("*"))


@pytest.mark.parametrize("argv,msg", [
    (["--id", "0"], "--id must be 1..250"),
    (["--board", "nope"], "unknown board"),
])
def test_bad_input_exit_2(argv: list[str], msg: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = cli_main(["flash", "--port", "/dev/null", "--dry-run", "--bundle", str(tmp_path / "y")] + argv)
    assert rc == 2
    assert msg in capsys.readouterr().err


def test_cli_lists_flash() -> None:
    r = subprocess.run([sys.executable, "-m", "groundstation.cli", "flash", "--help"], capture_output=True, text=True,
                       cwd=str(ROOT))
    assert r.returncode == 0 and "--dry-run" in r.stdout


class _PtyBoard:
    """The MicroPython unix port REPL on a pty, relayed to a second pty that mpremote opens as a 'board'."""

    def __init__(self, exe: str, cwd: Path, args: tuple[str, ...] = ()) -> None:
        import os
        import pty
        import threading
        import tty

        self.ma, sa = pty.openpty()
        self.mb, sb = pty.openpty()
        for fd in (sa, sb, self.mb):
            tty.setraw(fd)
        self.proc = subprocess.Popen([exe, *args], stdin=sa, stdout=sa, stderr=sa, close_fds=True, cwd=str(cwd))
        os.close(sa)
        self.port = os.ttyname(sb)
        self._sb = sb
        self.stop = False
        self.thread = threading.Thread(target=self._relay, daemon=True)
        self.thread.start()

    def _relay(self) -> None:
        import os
        import select

        while not self.stop and self.proc.poll() is None:
            r, _, _ = select.select([self.ma, self.mb], [], [], 0.05)
            for fd in r:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    continue
                os.write(self.mb if fd == self.ma else self.ma, data)

    def close(self) -> None:
        import os

        self.stop = True
        self.proc.kill()
        self.proc.wait()
        self.thread.join(timeout=2)
        for fd in (self.ma, self.mb, self._sb):
            os.close(fd)


@pytest.mark.micropython
def test_flash_copies_bundle_to_micropython_unix_repl(micropython: str, tmp_path: Path) -> None:
    board_fs = tmp_path / "board"
    board_fs.mkdir()
    b = _PtyBoard(micropython, board_fs)
    try:
        r = subprocess.run([sys.executable, "-m", "groundstation.cli", "flash", "--port", b.port, "--id", "6",
                            "--board", "sim", "--no-reset", "--bundle", str(tmp_path / "bundle")],
                           capture_output=True, text=True, timeout=90, cwd=str(ROOT))
    finally:
        b.close()
    assert r.returncode == 0, r.stdout + r.stderr
    for f in ("main.py", "app.mpy", "hal/sim_backend.mpy", "protocol/codec.mpy", "board.json"):
        assert (board_fs / f).exists(), f
    assert json.loads((board_fs / "data/params.json").read_text()) == {"SYSID_THISMAV": 6}
    assert (board_fs / "protocol/wire.mpy").read_bytes() == (tmp_path / "bundle/protocol/wire.mpy").read_bytes()
    assert "TAILBOT BOOTCHECK OK" in r.stderr             # the boot check ran on the board after the copy
    # the flashed tree boots on its own: main.py -> /board.json (sim backend) -> data/params.json (sysid 6)
    boot = subprocess.run([micropython, "main.py"], input='{"t": 0}\n{"quit": 1}\n', capture_output=True, text=True,
                          timeout=30, cwd=str(board_fs))
    assert boot.returncode == 0, boot.stderr
    assert json.loads(boot.stdout.splitlines()[0]) == {"hello": "tailbot", "tick_us": 10000, "sysid": 6, "frames": 1}


@pytest.mark.micropython
def test_flash_reports_a_firmware_that_does_not_fit_the_board_with_its_traceback(micropython: str,
                                                                                   tmp_path: Path) -> None:
    """A board whose heap is too small: the copy works, the boot check fails, and `tailbot flash` says
    why with the MicroPython traceback's last lines (exit 1, a link-level failure; no 'flashed car')."""
    board_fs = tmp_path / "board"
    board_fs.mkdir()
    b = _PtyBoard(micropython, board_fs, ("-X", "heapsize=64k"))
    try:
        r = subprocess.run([sys.executable, "-m", "groundstation.cli", "flash", "--port", b.port, "--id", "2",
                            "--board", "sim", "--no-reset", "--no-key", "--bundle", str(tmp_path / "bundle")],
                           capture_output=True, text=True, timeout=90, cwd=str(ROOT))
    finally:
        b.close()
    assert r.returncode == 1, r.stdout + r.stderr
    assert "failed its boot check" in r.stderr and "MemoryError: memory allocation failed" in r.stderr, r.stderr
    assert "traceback: File" in r.stderr and "flashed car" not in r.stderr
    assert (board_fs / "app.mpy").exists()


def test_boot_failure_parses_mpremote_output() -> None:
    out = ("TAILBOT noise\nTraceback (most recent call last):\n  File \"<stdin>\", line 2, in <module>\n"
           "  File \"bootcheck.py\", line 29, in run\nImportError: no module named 'app'\n")
    msg = flash.boot_failure(out)
    assert msg is not None and msg.startswith("ImportError: no module named 'app'")
    assert "bootcheck.py" in msg
    assert flash.boot_failure("TAILBOT BOOTCHECK OK alloc=1 free=2\n") is None
    mem = flash.boot_failure("Traceback (most recent call last):\nMemoryError: memory allocation failed\n")
    assert mem is not None and "manifest.py" in mem


def test_bundle_compiles_for_the_board_arch(tmp_path: Path) -> None:
    """mpy-cross gets -march from the board file ("arch"); a frozen board gets main.py only."""
    import os
    import stat

    log = tmp_path / "args.log"
    wrapper = tmp_path / "mpy-cross"
    wrapper.write_text("#!/bin/sh\necho \"$@\" >> %s\nexec %s \"$@\"\n" % (log, flash._tool("mpy-cross")))
    wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR)
    flash.build_bundle(tmp_path / "b", 3, "esp32_pwm", mpy_cross=str(wrapper))
    lines = log.read_text().splitlines()
    assert lines and all("-march=xtensawin" in ln for ln in lines)
    frozen = tmp_path / "frozen.json"
    cfg = json.loads((ROOT / "firmware/boards/esp32_pwm.json").read_text())
    cfg["code"] = "frozen"
    boards_dir = ROOT / "firmware" / "boards"
    name = "tmp_frozen_%d" % os.getpid()
    frozen = boards_dir / f"{name}.json"
    frozen.write_text(json.dumps(cfg))
    try:
        b = flash.build_bundle(tmp_path / "f", 3, name)
    finally:
        frozen.unlink()
    assert not any(f.endswith(".mpy") for f in b.files) and "main.py" in b.files and "board.json" in b.files


def test_bad_board_arch_and_code_are_refused(tmp_path: Path) -> None:
    import os

    boards_dir = ROOT / "firmware" / "boards"
    for key, val, msg in (("arch", "z80", "not an mpy-cross -march value"), ("code", "rom", '"code" must be')):
        cfg = {"backend": "sim", "data": "data", "heap": "128k", "arch": "x64", "code": "files", key: val}
        name = "tmp_bad_%d" % os.getpid()
        f = boards_dir / f"{name}.json"
        f.write_text(json.dumps(cfg))
        try:
            with pytest.raises(flash.BadInput, match=msg):
                flash.build_bundle(tmp_path / key, 1, name)
        finally:
            f.unlink()


def test_dry_run_leaves_no_copy_of_the_signing_key_behind(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 21: temporary files holding the key live in a private dir that is removed on every path."""
    import tempfile

    key = bytes(range(32))
    kf = tmp_path / "signing.key"
    kf.write_text(key.hex() + "\n")
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))
    monkeypatch.setattr(tempfile, "tempdir", None)
    rc = cli_main(["flash", "--port", "/dev/ttyUSB7", "--id", "4", "--key-file", str(kf), "--dry-run"])
    out = capsys.readouterr()
    assert rc == 0 and "data/signing.key" in out.out
    assert list(scratch.iterdir()) == []                  # the bundle and the key dir are gone
    # with --bundle the bundle stays, but the key was never written into it
    rc = cli_main(["flash", "--port", "/dev/ttyUSB7", "--id", "4", "--key-file", str(kf), "--dry-run",
                   "--bundle", str(tmp_path / "keep")])
    assert rc == 0 and (tmp_path / "keep" / "app.mpy").exists()
    assert not any(key.hex() in p.read_text(errors="ignore") for p in (tmp_path / "keep").rglob("*") if p.is_file())
    assert list(scratch.iterdir()) == []
    # and on a failing path (mpremote cannot reach the port) the key dir is removed too
    real_tool = flash._tool
    monkeypatch.setattr(flash, "_tool", lambda name: "/bin/false" if name == "mpremote" else real_tool(name))
    rc = cli_main(["flash", "--port", "/dev/ttyUSB7", "--id", "4", "--key-file", str(kf)])
    assert rc == 1
    assert list(scratch.iterdir()) == []

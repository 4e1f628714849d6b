"""Every file the board gets compiles with mpy-cross: protocol/ (except host-only generate.py,
dialect.py, build.py and _host* files) and everything under firmware/."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent.parent
HOST_ONLY = {"generate.py", "dialect.py", "build.py"}


def board_files() -> list[Path]:
    proto = [p for p in sorted((ROOT / "protocol").glob("*.py"))
             if p.name not in HOST_ONLY and not p.name.startswith("_host")]
    return proto + sorted((ROOT / "firmware").glob("**/*.py"))


def mpy_cross_exe() -> str:
    import mpy_cross

    return str(mpy_cross.mpy_cross)


def test_board_file_list_covers_the_codec():
    names = {p.name for p in board_files()}
    assert {"__init__.py", "codec.py", "messages.py", "script.py"} <= names
    assert not names & HOST_ONLY


@pytest.mark.parametrize("path", board_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_compiles_with_mpy_cross(path, tmp_path):
    out = tmp_path / (path.stem + ".mpy")
    r = subprocess.run([mpy_cross_exe(), "-o", str(out), str(path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, "%s does not compile for MicroPython:\n%s%s" % (path, r.stderr, r.stdout)
    assert out.stat().st_size > 0

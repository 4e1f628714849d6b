"""Firmware unit tests that run under the real MicroPython unix port (executor, params, failsafes, link).

The test bodies live in mp/*.py (MicroPython code); each pytest case runs one of them in a fresh
interpreter with its own data dir, so a failure shows the MicroPython traceback.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

MP_DIR = Path(__file__).resolve().parent / "mp"
ROOT = MP_DIR.parent.parent.parent


def _cases() -> list[tuple[str, str]]:
    out = []
    for script in ("executor_cases.py", "link_cases.py", "hal_cases.py"):
        for name in re.findall(r"^def (test_\w+)\(", (MP_DIR / script).read_text(), re.M):
            out.append((script, name))
    return out


@pytest.mark.micropython
@pytest.mark.parametrize("script,name", _cases(), ids=[f"{s[:-3]}::{n}" for s, n in _cases()])
def test_under_micropython(micropython: str, tmp_path: Path, script: str, name: str) -> None:
    r = subprocess.run([micropython, str(MP_DIR / script), str(ROOT), str(tmp_path), name],
                       capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    assert r.returncode == 0 and f"PASS {name}" in r.stdout, r.stdout + r.stderr


def test_case_discovery() -> None:
    assert len(_cases()) >= 20

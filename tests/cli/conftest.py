"""A real `tailbot sim` run shared by the tests that read its tlog and JSON (a few seconds)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]


def tailbot(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """`tailbot ARGS` as a user runs it (a new process with this worktree's code)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "groundstation.cli", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=600)


@pytest.fixture(scope="session")
def sim_run(tmp_path_factory) -> dict[str, Any]:
    """`tailbot sim --json` (no camera, CPython firmware): its JSON document, with the tlog path."""
    tmp = tmp_path_factory.mktemp("sim")
    r = tailbot("sim", "--no-camera", "--python", "cpython", "--json", "--out", str(tmp / "run"), cwd=tmp)
    assert r.returncode in (0, 1), r.stderr[-2000:]
    doc = json.loads(r.stdout)
    assert doc["out_dir"] == str(tmp / "run")
    return doc


@pytest.fixture(scope="session")
def sim_tlog(sim_run) -> Path:
    return Path(sim_run["out_dir"]) / "run.tlog"

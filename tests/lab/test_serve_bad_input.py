"""`tailbot sim serve` bad input: exit 2 with one line on stderr, before any car boots."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from tests.lab.lab_helpers import ROOT


def _serve(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "groundstation.cli", "sim", "serve", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize(("args", "words"), [
    (["no_such_scenario"], "no_such_scenario"),
    (["--camera-dropout", "banana"], "--camera-dropout"),
    (["--reboot", "r9@3"], "r9"),
    (["--link-loss", "2"], "--link-loss"),
    (["--base-port", "70000"], "--base-port"),
    (["--base-port", "-1"], "--base-port -1"),
    (["--base-port", "0", "--camera-port", "65536"], "--camera-port 65536"),
])
def test_bad_input_exits_2_with_one_line(args: list[str], words: str) -> None:
    res = _serve(*args)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and words in lines[0], res.stderr
    assert "Traceback" not in res.stderr and not res.stdout


def test_port_in_use_exits_2() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        res = _serve("--base-port", str(port))
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and str(port) in lines[0] and "--base-port" in lines[0], res.stderr

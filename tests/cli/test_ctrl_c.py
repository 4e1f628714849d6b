"""Ctrl-C ends a `tailbot` command even when a shell started it with SIGINT ignored (a script's background job)."""

from __future__ import annotations

import signal
import subprocess
import sys

PROBE = """
import signal, sys
sys.argv = ["tailbot", "view", "/nonexistent-run-folder"]
from groundstation.cli import main
rc = main()
print(rc, signal.getsignal(signal.SIGINT) is signal.default_int_handler)
"""


def _ignoring_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_the_command_line_restores_ctrl_c_when_started_with_sigint_ignored():
    out = subprocess.run([sys.executable, "-c", PROBE], preexec_fn=_ignoring_sigint, capture_output=True,
                         text=True, timeout=60)
    assert out.stdout.split() == ["2", "True"], out.stderr      # bad folder: exit 2; SIGINT handled again


def test_main_called_in_process_leaves_the_callers_signal_handling_alone():
    before = signal.getsignal(signal.SIGINT)
    from groundstation.cli import main

    assert main(["view", "/nonexistent-run-folder"]) == 2
    assert signal.getsignal(signal.SIGINT) is before

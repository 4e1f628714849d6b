"""Fixtures for the protocol tests: the generated pymavlink dialect and a MicroPython driver."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from proto_helpers import MicroPythonDriver  # noqa: E402


@pytest.fixture(scope="session")
def mav_mod():
    from protocol.dialect import ensure_dialect

    return ensure_dialect()


@pytest.fixture(scope="module")
def mp(micropython):
    drv = MicroPythonDriver(micropython)
    yield drv
    drv.close()

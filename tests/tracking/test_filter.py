"""PoseFilter on synthetic measurements: velocity, angle wrap, gating, stopped, coast/lost."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.tracking.filter import FilterConfig, PoseFilter


def test_velocity_and_heading_wrap():
    f = PoseFilter()
    rng = np.random.default_rng(0)
    for k in range(60):
        t = k / 30
        th = math.remainder(3.0 + 0.5 * t, 2 * math.pi)           # crosses +-pi
        f.update((0.2 * t + rng.normal(0, 0.001), -0.1 * t + rng.normal(0, 0.001), th), t)
    vx, vy, w = f.velocity()
    # velocity noise with 1 mm measurements is ~2.4 cm/s (1 sigma) at the default process noise
    assert vx == pytest.approx(0.2, abs=0.06) and vy == pytest.approx(-0.1, abs=0.06)
    assert w == pytest.approx(0.5, abs=0.1)
    assert abs(math.remainder(f.pose()[2] - math.remainder(3.0 + 0.5 * 59 / 30, 2 * math.pi), 2 * math.pi)) < 0.01


def test_jump_beyond_gate_reinitialises():
    f = PoseFilter()
    for k in range(10):
        f.update((0.01 * k, 0.0, 0.0), k / 30)
    f.update((1.0, 1.0, 0.0), 10 / 30)                             # picked up and put down elsewhere
    assert f.pose()[:2] == (1.0, 1.0) and f.velocity() == (0.0, 0.0, 0.0)


def test_stopped_and_lost():
    cfg = FilterConfig(dwell=0.5, coast=0.5)
    f = PoseFilter(cfg)
    rng = np.random.default_rng(1)
    for k in range(12):
        f.update((0.5 + rng.normal(0, 0.001), 0.2, 0.1), k / 30)
    assert not f.stopped(11 / 30)                                  # dwell not yet covered
    for k in range(12, 24):
        f.update((0.5 + rng.normal(0, 0.001), 0.2, 0.1), k / 30)
    assert f.stopped(23 / 30)
    f.update((0.53, 0.2, 0.1), 24 / 30)                            # moved 3 cm
    assert not f.stopped(24 / 30)
    assert not f.lost(24 / 30 + 0.4) and f.lost(24 / 30 + 0.6)

"""hil.kinematic: the bicycle stand-in world (interfaces.md section 5 API)."""

from __future__ import annotations

import math

import pytest

from hil.kinematic import KinematicWorld


def test_straight_drive_with_speed_lag() -> None:
    w = KinematicWorld()
    w.add_car("r1", 0.0, 0.0, 0.0)
    w.set_command("r1", 0.5, 0.0, 0)
    w.step(0.15)
    v_tau = w.cars["r1"].v
    assert 0.5 * 0.55 < v_tau < 0.5 * 0.7          # first-order lag: ~63 % after one time constant
    for _ in range(200):
        w.step(0.01)
    s = w.sensors("r1")
    x, y, th = w.poses()["r1"]
    assert abs(s["odo"] - x) < 1e-9 and abs(y) < 1e-12 and th == 0.0
    assert s["esc"]["rpm"] > 0 and s["hall"] == 0


def test_turning_matches_bicycle_and_steer_rate_limit() -> None:
    w = KinematicWorld()
    w.add_car(1, 0.0, 0.0, 0.0)
    w.set_command(1, 0.4, 0.3, 0)
    w.step(0.01)
    assert w.cars[1].steer == pytest.approx(w.model.steer_rate * 0.01)
    for _ in range(300):
        w.step(0.01)
    c = w.cars[1]
    assert c.gyro == pytest.approx(c.v * math.tan(0.3) / w.model.wheelbase)
    chain = w.chain(1)
    length = sum(math.dist(a, b) for a, b in zip(chain, chain[1:], strict=False))
    assert length == pytest.approx(0.70, abs=0.02)
    assert chain[-1] == (c.x, c.y)


def test_nan_command_is_ignored_and_unknown_car_named() -> None:
    w = KinematicWorld()
    w.add_car("r1")
    w.set_command("r1", float("nan"), float("inf"), 0)
    w.step(0.1)
    assert w.poses()["r1"] == (0.0, 0.0, 0.0)
    with pytest.raises(KeyError, match="no car 'r9'"):
        w.sensors("r9")

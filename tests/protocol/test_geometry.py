"""protocol.geometry.wrap: the one angle wrap (car and ground station)."""

import math

import pytest

from protocol.geometry import wrap


@pytest.mark.parametrize("a", [0.0, 1.0, -1.0, math.pi, 3.2, -3.2, 7.0, -7.0, 100.0, -100.0, -math.pi])
def test_wrap_lands_in_half_open_range_and_keeps_direction(a):
    w = wrap(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-12)


def test_wrap_returns_in_range_angle_unchanged():
    for a in (0.3, -2.9, math.pi):
        assert wrap(a) == a

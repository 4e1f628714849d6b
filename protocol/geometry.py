"""Plane geometry shared by the car and the ground station: angle wrapping.

Why: one definition of "the same heading" for the firmware's executor, the compiler, the planner,
the tracker and the HIL. MicroPython-safe (math only, no typing, no allocation beyond a float).
"""

import math

PI = math.pi
TWO_PI = 2.0 * math.pi


def wrap(a):
    """Angle `a` (rad) wrapped to (-pi, pi]; an angle already in range is returned unchanged."""
    if -PI < a <= PI:
        return a
    a = math.fmod(a, TWO_PI)
    if a > PI:
        a -= TWO_PI
    elif a <= -PI:
        a += TWO_PI
    return a

"""The part of the motion model (protocol/motion.py) the car runs: how a turning segment is set up,
where a SPLIT drives to, and how progress along a segment is counted.

Why a module of its own: the car loads a module whole into its RAM heap (128k on the smallest
board, tests/firmware/test_fw_budget.py), so the ground station's end poses and samples
(protocol/motion.py, built on these functions) stay off it. MicroPython-safe: math only.
"""

import math

from protocol.geometry import TWO_PI, wrap

try:
    from micropython import const
except ImportError:  # CPython
    def const(x):
        return x

# TAILBOT_SEG_* as const() (not protocol.script: the car loads that only for an upload, and this
# module at boot); tests/firmware/test_fw_budget.py checks them against protocol/messages.py.
_ARC = const(31001)
_STRIKE = const(31002)
_WIND = const(31003)
_UNWIND = const(31004)


def turn(kind, arg, z, x, y, cx, cy):
    """(sweep rad, radius, direction +1/-1) of a turning segment started at (x, y): ARC sweeps `arg`
    on its start distance from the centre (cx, cy); WIND/UNWIND `arg` turns on radius z (the start
    distance when z <= 0); STRIKE `arg` on radius z (0: the car's lock circle)."""
    sweep = arg
    r = z
    if kind == _WIND or kind == _UNWIND:
        sweep = TWO_PI * arg
    if (kind == _ARC or r <= 0.0) and kind != _STRIKE:
        r = math.sqrt((x - cx) * (x - cx) + (y - cy) * (y - cy))
    return sweep, r, (-1.0 if sweep < 0 else 1.0)


def split_target(x, y, h, speed, arg, z):
    """End point of a SPLIT started at (x, y, h): z along (speed >= 0) or against the heading for
    role 1 (arg 1), where it is for role 0."""
    d = z if int(arg) != 0 else 0.0
    s = -1.0 if speed < 0 else 1.0
    return x + s * d * math.cos(h), y + s * d * math.sin(h)


def turned(angle, last, direction):
    """How far (rad, > 0 when going the right way) an angle moved since `last` along `direction`."""
    return wrap(angle - last) * direction


def fraction(done, total):
    """Progress in 0..1 of `done` out of `total` (1 when there is nothing to do)."""
    if total <= 0.0:
        return 1.0
    return max(0.0, min(1.0, done / total))

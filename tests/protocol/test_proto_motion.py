"""protocol/motion.py: each segment kind's nominal end pose and the samples along it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol import motion
from protocol import script as S


def test_forward_and_reversing_arcs_turn_by_arg_round_the_centre():
    # forward, centre on the left: a quarter turn CCW
    assert motion.end_pose(S.Segment("ARC", 0.3, 0, 5.0, math.pi / 2, 0.0, 0.5), 0.0, 0.0, 0.0) == pytest.approx(
        (0.5, 0.5, math.pi / 2))
    # reversing with arg > 0: centre on the right, the car backs round it and its heading turns CCW
    assert motion.end_pose(S.Segment("ARC", -0.3, 0, 5.0, math.pi / 2, 0.0, -0.5), 0.0, 0.0, 0.0) == pytest.approx(
        (-0.5, -0.5, math.pi / 2))


@pytest.mark.parametrize("speed", [0.4, -0.4])
@pytest.mark.parametrize("arg", [1.0, -1.0])
def test_strike_runs_on_its_own_circle_on_the_side_of_sign_arg_times_sign_speed(speed, arg):
    seg = S.Segment("STRIKE", speed, 0, 5.0, arg, 9.0, 9.0, 0.25)         # (x, y) is not used by the car
    x, y, h = motion.end_pose(seg, 1.0, 2.0, 0.3)
    side = math.copysign(1.0, arg) * math.copysign(1.0, speed)
    centre = (1.0 - side * 0.25 * math.sin(0.3), 2.0 + side * 0.25 * math.cos(0.3))
    assert math.dist((x, y), centre) == pytest.approx(0.25) and h == pytest.approx(0.3 + arg)
    # z = 0: the lock radius given
    seg0 = S.Segment("STRIKE", speed, 0, 5.0, arg)
    assert math.dist(motion.end_pose(seg0, 0.0, 0.0, 0.0, lock_radius=0.4)[:2], (0.0, 0.4 * side)) == pytest.approx(0.4)


def test_wind_uses_its_radius_and_turns_line_and_split_go_straight():
    x, y, h = motion.end_pose(S.Segment("WIND", 0.3, 0, 20.0, 0.25, 0.0, 0.0, 0.3), 0.3, 0.0, math.pi / 2)
    assert (x, y, h) == pytest.approx((0.0, 0.3, math.pi))
    x, y, h = motion.end_pose(S.Segment("LINE", -0.3, 0, 5.0, 0.0, -1.0, 0.0), 0.0, 0.0, 0.0)
    assert (x, y) == (-1.0, 0.0) and abs(motion.wrap(h)) < 1e-12          # reversing keeps facing +x
    assert motion.end_pose(S.Segment("SPLIT", -0.3, 3, 5.0, 1.0, z=0.5), 1.0, 1.0, 0.0) == pytest.approx((0.5, 1.0, 0.0))
    assert motion.end_pose(S.Segment("SPLIT", 0.0, 3, 5.0, 0.0, z=0.5), 1.0, 1.0, 0.0) == (1.0, 1.0, 0.0)
    for seg in (S.Segment("HOLD", 0.0, 6, 1.0), S.Segment("HOOK", 1.0, 6, 1.0)):
        assert motion.end_pose(seg, 1.0, 2.0, 3.0) == (1.0, 2.0, 3.0) and motion.samples(seg, 1.0, 2.0, 3.0) == [
            (1.0, 2.0, 3.0)]


def test_dock_and_pair_are_not_modelled():
    for seg in (S.Segment("DOCK", 0.3, 2, 5.0, 1.0, 0.0, 0.0, 2.0), S.Segment("PAIR", 0.3, 0, 5.0, 1.0, 1.0, 0.0)):
        with pytest.raises(ValueError, match="not run by the car"):
            motion.end_pose(seg, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("seg", [S.Segment("LINE", 0.3, 0, 5.0, 0.0, 1.3, -0.4),
                                 S.Segment("ARC", -0.3, 0, 5.0, -2.0, 0.2, 0.5),
                                 S.Segment("WIND", 0.3, 0, 9.0, -1.5, 0.0, -0.3, 0.3),
                                 S.Segment("STRIKE", 1.5, 0, 5.0, 7.0, 0.0, 0.0, 0.2)])
def test_samples_start_at_the_start_end_at_the_end_pose_and_are_step_apart(seg):
    pts = motion.samples(seg, 0.0, 0.0, 0.0, step=0.02)
    assert pts[0] == (0.0, 0.0, 0.0) and pts[-1] == motion.end_pose(seg, 0.0, 0.0, 0.0)
    gaps = np.hypot(*np.diff(np.asarray(pts)[:, :2], axis=0).T)
    assert len(pts) > 10 and gaps.max() < 0.03 and gaps.min() > 0.01


def test_line_samples_are_numpy_linspace_bit_for_bit():
    """The fleet's samplers used numpy.linspace; the dock recipes' tail prediction depends on them."""
    seg = S.Segment("LINE", 0.3, 0, 5.0, 0.0, 1.2345, -0.6789)
    pts = np.asarray(motion.samples(seg, 0.1, 0.2, 0.0, step=0.02))
    n = max(2, int(math.hypot(1.2345 - 0.1, -0.6789 - 0.2) / 0.02))
    t = np.linspace(0, 1, n)
    assert np.array_equal(pts[1:-1, 0], 0.1 + t[1:-1] * (1.2345 - 0.1))
    assert np.array_equal(pts[1:-1, 1], 0.2 + t[1:-1] * (-0.6789 - 0.2))


def test_script_samples_chain_the_segments():
    sc = S.Script(1, [S.Segment("LINE", 0.3, 0, 5.0, 0.0, 1.0, 0.0), S.Segment("HOLD", 0.0, 6, 1.0),
                      S.Segment("ARC", 0.3, 0, 5.0, math.pi, 1.0, 0.5)])
    pts = motion.script_samples(sc, 0.0, 0.0, 0.0)
    assert pts[0] == (0.0, 0.0, 0.0) and pts[-1][:2] == pytest.approx((1.0, 1.0)) and abs(abs(pts[-1][2]) - math.pi) < 1e-6
    assert len(pts) == len(set(pts))                                    # no segment start repeated

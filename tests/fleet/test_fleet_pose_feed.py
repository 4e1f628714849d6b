"""Pose forwarding: each tracked pose goes to the car once per camera capture, so its age on arrival is
constant (what the firmware's POSE_LAG compensation assumes)."""

from __future__ import annotations

import pytest

from groundstation.fleet.session import CarSession, PoseFeed


def _poses(out):
    return [o for o in out if o.name == "TAILBOT_POSE"]


def test_a_capture_is_forwarded_once_in_the_first_poll_after_it_arrives():
    s = CarSession("r1")
    sent = []
    # a 10 Hz camera read by a 50 Hz ground-station loop: the same capture is fed five times
    for k in range(50):
        now = 1.0 + 0.02 * k
        cap = 1.0 + 0.1 * (k // 5)
        s.set_pose(0, PoseFeed(0.1 * k, 0.0, 0.0, at=cap))
        for o in _poses(s.poll(now)):
            sent.append((now, o.fields["time_usec"] * 1e-6))
    assert len(sent) == 10                                   # one per capture, none repeated
    assert [round(c, 6) for _, c in sent] == [round(1.0 + 0.1 * i, 6) for i in range(10)]
    assert all(abs(now - cap) < 1e-9 for now, cap in sent)   # sent in the cycle the capture arrived


def test_truth_fed_every_cycle_is_rate_limited_to_pose_hz():
    s = CarSession("r1")
    n = 0
    for k in range(100):                                      # 2 s of 50 Hz, a fresh pose every cycle
        now = 0.02 * k
        s.set_pose(0, PoseFeed(0.0, 0.0, 0.0, at=now))
        n += len(_poses(s.poll(now)))
    assert 19 <= n <= 21                                      # 10 Hz


def test_stale_poses_are_never_resent_and_a_clock_reset_resends():
    s = CarSession("r1")
    s.set_pose(1, PoseFeed(1.0, 2.0, 0.0, stopped=True, at=5.0))
    assert len(_poses(s.poll(5.0))) == 1
    assert _poses(s.poll(5.1)) == [] and _poses(s.poll(5.3)) == []   # tracking lost: nothing new to send
    s.set_pose(1, PoseFeed(1.0, 2.0, 0.0, at=6.0))
    assert _poses(s.poll(6.7)) == []                          # older than pose_max_age (0.5 s) on arrival
    s.set_pose(1, PoseFeed(1.0, 2.0, 0.0, at=0.5))            # a source whose clock restarted
    assert len(_poses(s.poll(0.6))) == 1


def test_tracking_age_counts_poses_too_old_to_forward():
    """A pose older than the forwarding limit is still a tracked car (issue 30): `tracked` keeps its
    capture time for the monitor and the start gate; only fresh poses are forwarded."""
    from groundstation.fleet.loop import Fleet

    f = Fleet({})
    f.feed_poses(10.0, {"r1": (0.0, 0.0, 0.0)}, captured=9.9)
    f.tracked({"r1": 10.3, "o1": 10.2})                 # tracked 0.4 s late: not forwarded, still tracked
    assert f.pose_age("r1", 10.7) == pytest.approx(0.4) and f.seen["o1"] == 10.2
    f.tracked({"r1": 10.0})                             # an older capture never moves it back
    assert f.seen["r1"] == 10.3

"""Floor markers seen by a pose source accumulate over every tracked frame (runtime/poses.py), so the
preflight's `markers` check does not depend on which frames a threaded camera happened to publish."""

from __future__ import annotations

from types import SimpleNamespace

from groundstation.runtime.poses import TrackerPoses


class _Tracker:
    """Marker detections only on some frames, as the real tracker's full passes."""

    def __init__(self, seen_per_frame):
        self.seen = list(seen_per_frame)

    def update(self, image, t):
        return SimpleNamespace(markers_seen=self.seen.pop(0), entities={}, poses=dict)


def test_markers_seen_so_far_keeps_markers_of_frames_no_longer_the_newest():
    poses = TrackerPoses(_Tracker([(0, 1, 2, 3), (), (), (1,)]))
    for k in range(4):
        poses.frame(object(), 0.1 * k)
    assert poses.last_state.markers_seen == (1,)
    assert poses.markers_seen_so_far == frozenset({0, 1, 2, 3})


def test_a_dropped_frame_adds_no_marker():
    poses = TrackerPoses(_Tracker([(0,), (5,)]), frame_ok=lambda t: t < 0.05)
    poses.frame(object(), 0.0)
    poses.frame(object(), 0.1)            # dropped (camera dropout): never tracked
    assert poses.markers_seen_so_far == frozenset({0})

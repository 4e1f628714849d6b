"""Pose accuracy on rendered frames: 5 m x 5 m arena, 1080p from 3 m, 10 cm tags, with distortion."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from groundstation.tracking import Tracker
from hil.camera import VirtualCamera

from .conftest import DIST, pose_error, random_poses


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_tag_found_and_pose_within_1cm_1deg(scene_1080, seed):
    cam = VirtualCamera(scene_1080, seed=seed, dist=DIST, tilt=(0.01 * seed, -0.008))
    tr = Tracker(scene_1080, cam.intrinsics, roi=False)
    rng = np.random.default_rng(100 + seed)
    for k in range(4):
        truth = random_poses(scene_1080, rng)
        st = tr.update(cam.render(truth), k / 30)
        assert st.markers_seen == (0, 1, 2, 3)
        assert st.camera_from_markers
        for eid, p in truth.items():
            m = st.entities[eid].measured
            assert m is not None, f"{eid} not detected at {p}"
            d, h = pose_error(m, p)
            assert d <= 0.01 and h <= 1.0, (eid, p, m, d, h)


def test_raised_tags_off_axis_within_1cm_and_height_matters(scene_1080, camera_1080):
    """Robot tags 12 cm up, near the arena corners (~2.9 m off-axis at the floor)."""
    rob = [r.id for r in scene_1080.robots]
    corners = [(-2.15, -1.85, 0.3), (1.85, 2.15, -2.0), (2.2, -1.8, 1.2)]   # clear of the markers
    truth = {rid: c for rid, c in zip(rob, corners, strict=True)}
    frame = camera_1080.render(truth)
    st = Tracker(scene_1080, camera_1080.intrinsics, roi=False).update(frame, 0.0)
    for rid, p in truth.items():
        d, h = pose_error(st.entities[rid].measured, p)
        assert d <= 0.01 and h <= 1.0, (rid, d, h)
    # Control: a tracker told the tags lie on the floor is off by centimetres at the corners,
    # so the per-entity plane height is what makes the figure above.
    flat = dataclasses.replace(scene_1080, robots=tuple(
        dataclasses.replace(r, tag=dataclasses.replace(r.tag, height=0.0)) for r in scene_1080.robots))
    st2 = Tracker(flat, camera_1080.intrinsics, roi=False).update(frame, 0.0)
    worst = max(pose_error(st2.entities[rid].measured, p)[0] for rid, p in truth.items())
    assert worst > 0.05


def test_apriltag_backend_same_accuracy(scene_1080, camera_1080):
    rng = np.random.default_rng(7)
    truth = random_poses(scene_1080, rng)
    st = Tracker(scene_1080, camera_1080.intrinsics, backend="apriltag", roi=False).update(
        camera_1080.render(truth), 0.0)
    assert st.markers_seen == (0, 1, 2, 3)
    for eid, p in truth.items():
        d, h = pose_error(st.entities[eid].measured, p)
        assert d <= 0.01 and h <= 1.0, (eid, d, h)


def test_camera_pose_recovered_from_markers(scene_1080, camera_1080):
    from groundstation.tracking.geometry import camera_centre

    tr = Tracker(scene_1080, camera_1080.intrinsics, roi=False)
    tr.update(camera_1080.render({}), 0.0)
    est = camera_centre(tr.rvec, tr.tvec)
    true = camera_centre(*camera_1080.extrinsics)
    assert np.linalg.norm(est - true) < 0.01
    assert tr.camera_rms is not None and tr.camera_rms < 0.3

"""Both detector backends report OpenCV's corner convention; the pyapriltags conversion is measured."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.tracking.detect import AprilTagBackend, make_detector
from groundstation.tracking.geometry import entity_tag_pose, tag_corners_world
from groundstation.tracking.refine import refine_many

from .conftest import random_poses


def _truth(scene, cam, poses):
    out = {m.id: cam.project(tag_corners_world(m.position, m.yaw, m.size, 0.0)) for m in scene.markers}
    for e in list(scene.robots) + list(scene.objects):
        c, yaw = entity_tag_pose(poses[e.id], e.tag)
        out[e.tag.id] = cam.project(tag_corners_world(c, yaw, e.tag.size, e.tag.height))
    return out


@pytest.fixture(scope="module")
def frame_and_truth(scene_1080, camera_1080):
    poses = random_poses(scene_1080, np.random.default_rng(11))
    return camera_1080.render(poses), _truth(scene_1080, camera_1080, poses)


@pytest.mark.parametrize("backend", ["aruco", "apriltag"])
def test_corners_match_rendered_truth(frame_and_truth, backend):
    frame, truth = frame_and_truth
    dets = {d.id: d for d in make_detector(backend).detect(frame)}
    assert set(dets) == set(truth)
    ids = sorted(truth)
    raw = np.stack([dets[i].corners for i in ids])
    ref = refine_many(frame, raw)
    exp = np.stack([truth[i] for i in ids])
    rms_raw = float(np.sqrt(np.mean(np.sum((raw - exp) ** 2, axis=2))))
    rms_ref = float(np.sqrt(np.mean(np.sum((ref - exp) ** 2, axis=2))))
    assert rms_ref < 0.15, rms_ref          # edge-fit refinement: ~0.08 px on 21-25 px tags
    assert rms_raw < 1.0                    # same corner order and pixel convention before refinement
    if backend == "apriltag":
        assert rms_raw < 0.2                # AprilTag's own edge refinement is already good


def test_pyapriltags_raw_convention_differs_and_is_converted(frame_and_truth):
    """Raw pyapriltags corners run the other way round and sit +0.5 px off OpenCV's."""
    from pyapriltags import Detector

    frame, truth = frame_and_truth
    raw = {r.tag_id: np.asarray(r.corners) for r in Detector(families="tag36h11", quad_decimate=1.0).detect(frame)}
    errs = []
    for i, exp in truth.items():
        assert np.max(np.abs(raw[i] - exp)) > 2.0              # not OpenCV order as delivered
        errs.append(raw[i][list(np.argsort(AprilTagBackend.ORDER))] - exp)
    err = np.array(errs)
    assert np.allclose(err.mean(axis=(0, 1)), -AprilTagBackend.SHIFT, atol=0.1)   # the half-pixel offset
    assert float(np.sqrt(np.mean((err + AprilTagBackend.SHIFT) ** 2))) < 0.2


def test_roi_offset_is_added(frame_and_truth):
    frame, truth = frame_and_truth
    i, exp = next(iter(truth.items()))
    x0, y0 = (int(v) - 40 for v in exp.min(axis=0))
    crop = frame[y0:y0 + 120, x0:x0 + 120]
    for backend in ("aruco", "apriltag"):
        d = {d.id: d for d in make_detector(backend).detect(crop, offset=(x0, y0))}
        assert np.max(np.abs(d[i].corners - exp)) < 1.0


def test_corner_order_matches_contract_tag_frame(scene_1080):
    """CONTRACTS.md: x axis corner 0 -> 1 along (cos yaw, sin yaw); y axis corner 3 -> 0.
    The camera looks down with image x = world x and image y = -world y, so an unrotated
    tag has corner 1 to the right of corner 0 and corner 0 above corner 3 in the image."""
    from hil.camera import VirtualCamera

    cam = VirtualCamera(scene_1080, seed=1, noise=0)
    frame = cam.render({"o1": (0.3, 0.2, 0.0)})
    d = {d.id: d for d in make_detector("aruco").detect(frame)}[40].corners
    assert d[1, 0] - d[0, 0] > 15 and abs(d[1, 1] - d[0, 1]) < 1
    assert d[3, 1] - d[0, 1] > 15 and abs(d[3, 0] - d[0, 0]) < 1

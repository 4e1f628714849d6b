"""Tracker behaviour over sequences: ROI tracking, occlusion (coast, lost), stopped flag, errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from groundstation.errors import BadInput
from groundstation.tracking import Tracker
from hil.camera import VirtualCamera, grid_scenario

from .conftest import pose_error

FPS = 30.0


@pytest.fixture(scope="module")
def scene():
    return grid_scenario(2, 2, arena=(5.0, 5.0), resolution=(1920, 1080))


@pytest.fixture(scope="module")
def cam(scene):
    return VirtualCamera(scene, seed=3, dist=[-0.05, 0.01, 0, 0, 0])


def moving(k: int) -> dict:
    """r1 drives straight at 0.3 m/s, r2 circles, o1 and o2 stand still."""
    t = k / FPS
    return {"r1": (-1.5 + 0.3 * t, 0.5, 0.0), "r2": (1.0 + 0.4 * math.cos(t), -1.0 + 0.4 * math.sin(t), t + math.pi / 2),
            "o1": (-0.5, -1.2, 0.4), "o2": (0.8, 1.3, -2.0)}


def test_roi_tracking_finds_everything_with_periodic_full_passes(scene, cam):
    tr = Tracker(scene, cam.intrinsics, full_every=10)
    kinds = []
    for k in range(22):
        truth = moving(k)
        st = tr.update(cam.render(truth), k / FPS)
        kinds.append(st.full_frame)
        for eid, p in truth.items():
            m = st.entities[eid].measured
            assert m is not None, (k, eid)
            d, h = pose_error(m, p)
            assert d < 0.01 and h < 1.0
    # a full pass, then 10 ROI-only frames, then the next full pass
    assert [k for k, full in enumerate(kinds) if full] == [0, 11]


def test_two_frame_occlusion_is_coasted_then_reacquired(scene, cam):
    tr = Tracker(scene, cam.intrinsics)
    for k in range(40):
        truth = moving(k)
        hidden = {"r1"} if k in (20, 21) else set()
        st = tr.update(cam.render(truth, extras={"hidden": hidden}), k / FPS)
        r1 = st.entities["r1"]
        if k in (20, 21):
            assert not r1.visible and not r1.lost and r1.measured is None
            d, _ = pose_error(r1.pose, truth["r1"])
            assert d < 0.01, f"coasted pose off by {d:.4f} m"
            assert "r1" in st.poses()
        elif k > 0:
            assert r1.visible, k
        if k >= 10:
            vx, vy, _ = r1.velocity
            assert abs(vx - 0.3) < 0.03 and abs(vy) < 0.03
    assert not st.full_frame or st.frame % 15 == 0         # back to ROI tracking after the occlusion


def test_long_occlusion_marks_lost_and_reacquires(scene, cam):
    tr = Tracker(scene, cam.intrinsics)
    lost_seen = False
    for k in range(50):
        truth = moving(k)
        hidden = {"o1"} if 5 <= k < 30 else set()
        st = tr.update(cam.render(truth, extras={"hidden": hidden}), k / FPS)
        o1 = st.entities["o1"]
        if k >= 5 + int(0.5 * FPS) + 2 and k < 30:
            assert o1.lost and "o1" not in st.poses() and "o1" not in st.to_json()["entities"]
            lost_seen = True
        if k >= 31:
            assert o1.visible and not o1.lost
    assert lost_seen


def test_stopped_flag(scene, cam):
    tr = Tracker(scene, cam.intrinsics)
    for k in range(int(1.0 * FPS)):
        st = tr.update(cam.render(moving(k)), k / FPS)
    assert st.entities["o1"].stopped and st.entities["o2"].stopped
    assert not st.entities["r1"].stopped and not st.entities["r2"].stopped


def test_json_line_matches_contract(scene, cam):
    st = Tracker(scene, cam.intrinsics).update(cam.render(moving(0)), 0.25)
    doc = st.to_json()
    assert set(doc) == {"frame", "t", "entities"} and doc["frame"] == 0 and doc["t"] == 0.25
    assert set(doc["entities"]) == {"r1", "r2", "o1", "o2"}
    assert all(len(v) == 3 for v in doc["entities"].values())


def test_bad_inputs(scene, cam):
    dup = dataclasses.replace(scene, objects=(dataclasses.replace(scene.objects[0], tag=scene.robots[0].tag),))
    with pytest.raises(BadInput, match="tag id 20"):
        Tracker(dup, cam.intrinsics)
    tr = Tracker(scene, cam.intrinsics)
    tr.update(cam.render(moving(0)), 1.0)
    with pytest.raises(BadInput, match="backwards"):
        tr.update(cam.render(moving(0)), 0.5)
    with pytest.raises(BadInput, match="aspect"):
        tr.update(np.zeros((1000, 1000), np.uint8), 2.0)
    big = dataclasses.replace(scene, objects=(dataclasses.replace(
        scene.objects[0], tag=dataclasses.replace(scene.objects[0].tag, id=600)),))
    with pytest.raises(BadInput, match="not an AprilTag 36h11 id"):
        Tracker(big, cam.intrinsics)
    with pytest.raises(BadInput, match="unknown detector backend"):
        Tracker(scene, cam.intrinsics, backend="nope")


def test_scaled_frames_use_scaled_intrinsics(scene):
    """The same lens delivering 1280x720 frames (tags ~14 px: aruco switches to 2x detection)."""
    import cv2

    cam = VirtualCamera(scene, seed=3, dist=[-0.05, 0.01, 0, 0, 0])
    truth = moving(3)
    small = cv2.resize(cam.render(truth), (1280, 720), interpolation=cv2.INTER_AREA)
    st = Tracker(scene, cam.intrinsics, roi=False).update(small, 0.0)
    for eid in ("r1", "o1"):
        d, _ = pose_error(st.entities[eid].measured, truth[eid])
        assert d < 0.01


def test_motion_blur_still_tracked(scene):
    cam = VirtualCamera(scene, seed=9, motion_blur=1 / 60)
    tr = Tracker(scene, cam.intrinsics)
    for k in range(6):
        truth = moving(k)
        vel = {"r1": (0.6, 0.0, 0.0)}
        truth["r1"] = (-1.5 + 0.6 * k / FPS, 0.5, 0.0)
        st = tr.update(cam.render(truth, extras={"velocities": vel}), k / FPS)
        d, h = pose_error(st.entities["r1"].measured, truth["r1"])
        assert d < 0.01 and h < 1.0


def test_a_tag_that_jumps_out_of_its_window_is_found_in_the_same_frame(scene, cam):
    """A strike takes an object from rest to 1.5 m/s between frames: the window around the predicted
    (resting) pose misses it, so the tracker searches the full frame at once instead of losing it."""
    tr = Tracker(scene, cam.intrinsics)
    for k in range(8):
        tr.update(cam.render(moving(k)), k / FPS)
    truth = moving(8)
    truth["o1"] = (truth["o1"][0] + 0.35, truth["o1"][1] + 0.10, truth["o1"][2] + 1.0)
    st = tr.update(cam.render(truth), 8 / FPS)
    o1 = st.entities["o1"]
    assert o1.visible and st.full_frame
    d, _ = pose_error(o1.measured, truth["o1"])
    assert d < 0.01
    truth = moving(9)
    truth["o1"] = (truth["o1"][0] + 0.40, truth["o1"][1] + 0.10, truth["o1"][2] + 1.0)
    st = tr.update(cam.render(truth), 9 / FPS)
    assert st.entities["o1"].visible and not st.full_frame     # back in its (re-centred) window

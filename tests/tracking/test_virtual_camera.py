"""The HIL virtual camera: determinism, options, speed budget."""

from __future__ import annotations

import time

import numpy as np

from groundstation.tracking.camera_model import load_calibration
from hil.camera import VirtualCamera, grid_scenario


def test_deterministic_and_options(tmp_path):
    sc = grid_scenario(2, 2)
    poses = {r.id: r.pose for r in sc.robots} | {o.id: o.pose for o in sc.objects}
    a = VirtualCamera(sc, seed=5).render(poses)
    b = VirtualCamera(sc, seed=5).render(poses)
    assert a.shape == (1080, 1920) and a.dtype == np.uint8 and np.array_equal(a, b)
    bgr = VirtualCamera(sc, seed=5, color=True).render(poses)
    assert bgr.shape == (1080, 1920, 3)
    cam = VirtualCamera(sc, seed=5, noise=0, motion_blur=1 / 30)
    still = cam.render(poses)
    blurred = cam.render(poses, extras={"velocities": {"r1": (1.0, 0.0, 0.0)}})
    assert np.abs(still.astype(int) - blurred.astype(int)).sum() > 10000
    hidden = cam.render(poses, extras={"hidden": {"r1"}})
    assert not np.array_equal(hidden, still)
    cam.write_calibration(tmp_path / "c.yaml")
    m = load_calibration(tmp_path / "c.yaml")
    assert np.allclose(m.K, cam.intrinsics.K)


def test_render_budget_1080p():
    sc = grid_scenario(4, 8)
    cam = VirtualCamera(sc, seed=0, dist=[-0.05, 0.01, 0, 0, 0])
    poses = {r.id: r.pose for r in sc.robots} | {o.id: o.pose for o in sc.objects}
    ts = []
    for k in range(15):
        t0 = time.process_time()          # CPU time: other jobs on a shared CI machine do not count
        cam.render({e: (p[0] + 0.01 * k, p[1], p[2] + 0.1 * k) for e, p in poses.items()})
        ts.append(time.process_time() - t0)
    # budget 10-20 ms per 1080p frame (~4-5 ms on an idle 2-core machine)
    assert float(np.median(ts)) < 0.020


def test_from_scenario_hil_table():
    import dataclasses

    import pytest

    from groundstation.errors import BadInput

    sc = grid_scenario(1, 1)
    sc2 = dataclasses.replace(sc, hil={"camera": {"noise": 0.0, "distortion": [-0.1, 0.0, 0.0, 0.0, 0.0],
                                                  "tilt": [0.01, 0.0]}})
    cam = VirtualCamera.from_scenario(sc2, seed=1)
    assert cam.noise == 0.0 and cam.intrinsics.dist[0] == -0.1
    with pytest.raises(BadInput, match="hil.camera.nois"):
        VirtualCamera.from_scenario(dataclasses.replace(sc, hil={"camera": {"nois": 1}}))


def test_a_tag_redrawn_from_the_cache_gives_the_pixels_of_a_fresh_warp():
    """Frames of objects at rest, a car passing over one's tag, a car parking: the per-tag cache of
    drawn pixels (same pose, same pixels under it) must not change a single pixel."""
    sc = grid_scenario(1, 2)
    r1, o1, o2 = sc.robots[0], sc.objects[0], sc.objects[1]
    cached, fresh = VirtualCamera(sc, seed=3), VirtualCamera(sc, seed=3)
    hits = 0
    for k in range(30):
        x = r1.pose[0] + (0.05 * k if k < 20 else 1.0)                 # drives over o1's tag, then parks
        poses = {r1.id: (x, o1.pose[1] if 5 <= k < 15 else r1.pose[1], 0.2), o1.id: o1.pose, o2.id: o2.pose}
        chains = {r1.id: [(x - 0.2 - 0.03 * i, poses[r1.id][1]) for i in range(8)]}
        before = dict(cached._drawn)
        a = cached.render(poses, {"chains": chains})
        hits += sum(1 for tid, e in cached._drawn.items() if before.get(tid) is e)
        fresh._drawn.clear()
        assert np.array_equal(a, fresh.render(poses, {"chains": chains})), k
    assert hits > 30                        # the cache served most of the resting tags

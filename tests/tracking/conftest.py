"""Helpers for the tracking tests: rendered scenes with known truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.camera import VirtualCamera, grid_scenario

DIST = [-0.08, 0.02, 0.0005, -0.0003, 0.0]   # barrel distortion of a wide overhead lens


def pose_error(measured, truth) -> tuple[float, float]:
    """(position error m, heading error deg)."""
    d = math.hypot(measured[0] - truth[0], measured[1] - truth[1])
    h = abs(math.degrees(math.remainder(measured[2] - truth[2], 2 * math.pi)))
    return d, h


def random_poses(scenario, rng: np.random.Generator, margin: float = 0.35) -> dict:
    """Random poses over the whole arena (so tags are seen far off the optical axis)."""
    aw, ah = scenario.arena.size
    out = {}
    for e in list(scenario.robots) + list(scenario.objects):
        out[e.id] = (rng.uniform(-aw / 2 + margin, aw / 2 - margin), rng.uniform(-ah / 2 + margin, ah / 2 - margin),
                     rng.uniform(-math.pi, math.pi))
    return out


@pytest.fixture(scope="session")
def scene_1080():
    """5 m x 5 m arena, 1920x1080 camera 3 m up, 10 cm tags (robots at 12 cm, objects at 5 cm)."""
    sc = grid_scenario(3, 3, arena=(5.0, 5.0), resolution=(1920, 1080), height=3.0,
                       robot_tag_offset=(0.04, -0.02), robot_tag_yaw=0.5)
    return sc


@pytest.fixture(scope="session")
def camera_1080(scene_1080):
    return VirtualCamera(scene_1080, seed=0, dist=DIST, tilt=(0.012, -0.008))

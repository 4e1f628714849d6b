"""Collision geometry against a brute-force check (dense sampling of each swept segment)."""

from __future__ import annotations

import numpy as np

from groundstation.planning.geometry import Workspace
from groundstation.scenario import Arena, Obstacle

SQUARE = 0.35
ARENA = Arena(size=(5.18, 4.27), obstacles=(Obstacle(((-SQUARE, -SQUARE), (SQUARE, -SQUARE), (SQUARE, SQUARE),
                                                       (-SQUARE, SQUARE))),))


def _square_distance(pts):
    d = np.maximum(np.abs(pts) - SQUARE, 0.0)
    return np.hypot(d[..., 0], d[..., 1])


def test_points_and_segments_match_bruteforce():
    ws = Workspace.from_arena(ARENA)
    rng = np.random.default_rng(0)
    p = rng.uniform(-1, 1, (5000, 2))
    q = p + rng.normal(0, 0.3, (5000, 2))
    r = 0.075
    t = np.linspace(0, 1, 400)[None, :, None]
    along = p[:, None] + t * (q - p)[:, None]
    brute_seg = ~(_square_distance(along) <= r).any(1) & ws.in_arena(p, r) & ws.in_arena(q, r)
    assert np.array_equal(ws.segments_free(p, q, r), brute_seg)
    assert np.array_equal(ws.points_free(p, r), _square_distance(p) > r)
    assert np.all(ws.clearance(np.array([[0.0, 0.0]])) < 0)
    assert not ws.points_free(np.array([[2.58, 0.0]]), r)[0]          # too close to the wall

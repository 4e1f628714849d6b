"""Collision geometry against a brute-force check (dense sampling of each swept segment)."""

from __future__ import annotations

import numpy as np
import pytest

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


def test_an_object_pressed_against_an_obstacle_may_leave_but_not_go_in():
    ws = Workspace.from_arena(ARENA)
    r = 0.075
    p = np.array([[SQUARE + 0.07, 0.0]])                      # 7 cm from the face: overlapping by 5 mm
    m, extra = ws.departure_margins(p, r, 0.05)
    assert m[0] == pytest.approx(0.069) and extra[0] == 0.0
    away = np.array([[SQUARE + 0.5, 0.0]])
    into = np.array([[SQUARE + 0.02, 0.3]])
    along = np.array([[SQUARE + 0.07, 0.3]])
    assert ws.segments_free(p, away, m, extra)[0] and ws.segments_free(p, along, m, extra)[0]
    assert not ws.segments_free(p, into, m, extra)[0]
    assert not ws.segments_free(p, away, r)[0]                # the plain check refuses every move
    # with room to spare the extra margin applies in full, to obstacles only
    q = np.array([[SQUARE + 0.5, -0.8]])
    m2, extra2 = ws.departure_margins(q, r, 0.05)
    assert m2[0] == r and extra2[0] == pytest.approx(0.05)
    past = np.array([[SQUARE + 0.10, 0.0]])                   # ends 0.10 m from the face
    assert ws.segments_free(q, past, r)[0] and not ws.segments_free(q, past, m2, extra2)[0]


def test_the_tree_grows_from_an_object_pressed_against_the_block():
    from groundstation.planning.models import load_model
    from groundstation.planning.rrt import TreeConfig, build_tree, make_actions

    ws = Workspace.from_arena(ARENA)
    model = load_model("paper")
    actions = make_actions(model, ("U0", "U1", "U2"), None)
    start = np.array([SQUARE + 0.07, 0.0, 0.0])
    tree = build_tree(start, np.array([1.5, 0.0, np.pi]), ws, model, actions, TreeConfig(nodes=300, particles=10),
                      np.random.default_rng(1))
    assert tree.n == 300
    par = tree.parent[1:tree.n]
    d0 = _square_distance(tree.state[par, :2])
    for t in np.linspace(0, 1, 25):
        pts = tree.state[par, :2] + t * (tree.state[1:tree.n, :2] - tree.state[par, :2])
        assert np.all(_square_distance(pts) >= np.minimum(d0, 0.075 + 0.05) - 2e-3)

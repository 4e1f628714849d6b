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
    cfg = TreeConfig(nodes=300, particles=10, obstacle_margin=0.05)      # the margin, when one is asked for, holds
    tree = build_tree(start, np.array([1.5, 0.0, np.pi]), ws, model, actions, cfg, np.random.default_rng(1))
    assert tree.n == 300
    par = tree.parent[1:tree.n]
    d0 = _square_distance(tree.state[par, :2])
    for t in np.linspace(0, 1, 25):
        pts = tree.state[par, :2] + t * (tree.state[1:tree.n, :2] - tree.state[par, :2])
        assert np.all(_square_distance(pts) >= np.minimum(d0, 0.075 + cfg.obstacle_margin) - 2e-3)


def _u2_with_waypoint(wp):
    import json

    from groundstation.planning.models import models_dir, parse_model

    doc = json.loads((models_dir() / "paper.json").read_text())
    if wp is not None:
        doc["primitives"]["U2"]["path_waypoint"] = wp
    return parse_model(doc, "paper.json + path_waypoint").primitive("U2")


def test_a_calibrated_path_waypoint_bends_the_obstacle_check():
    from groundstation.planning.rrt import path_free

    ws = Workspace.from_arena(ARENA)
    # a throw passing 0.2 m below the block: the chord is clear, a path bulging 0.32 of 0.8 m left is not
    before, after = np.array([[-0.4, -0.6]]), np.array([[0.4, -0.6]])
    cw = np.array([-1])
    straight, bent = _u2_with_waypoint(None), _u2_with_waypoint([0.5, 0.32])
    assert straight.path_waypoint is None and bent.path_waypoint == (0.5, 0.32)
    assert path_free(ws, straight, before, after, cw, 0.075, 0.0)[0]
    assert not path_free(ws, bent, before, after, cw, 0.075, 0.0)[0]
    # the other sense mirrors the bulge (to the right of travel, away from the block)
    assert path_free(ws, bent, before, after, np.array([1]), 0.075, 0.0)[0]
    w = bent.transition_path(before, after, cw)[1]
    assert w[0] == pytest.approx([0.0, -0.6 + 0.32 * 0.8])
    # particles: (nodes, P, 2) points with one sense per node
    pts = np.broadcast_to(before[:, None, :], (1, 4, 2))
    assert path_free(ws, bent, pts, np.broadcast_to(after[:, None, :], (1, 4, 2)), cw[:, None], 0.075, 0.0).shape == (1, 4)


@pytest.mark.parametrize("wp", [[1.5, 0.3], [0.5, 2.0], [0.5]])
def test_path_waypoint_is_validated(wp):
    from groundstation.errors import BadInput

    with pytest.raises(BadInput, match="path_waypoint"):
        _u2_with_waypoint(wp)


def test_a_gap_narrower_than_the_car_plus_its_margin_is_refused_one_block_is_not():
    """Workspace.points_free's `gap` (TreeConfig.gap_margin): between two blocks 0.30 m apart a 0.12 m car
    with 0.10 m a side does not fit; beside one block, or at a wide gap's middle, it does."""
    wall = Arena(size=(4.0, 4.0), obstacles=(
        Obstacle(((0.5, -2.0), (0.54, -2.0), (0.54, 0.35), (0.5, 0.35))),
        Obstacle(((0.5, 0.65), (0.54, 0.65), (0.54, 2.0), (0.5, 2.0))),
    ))
    ws = Workspace.from_arena(wall)
    in_gap = np.array([[0.52, 0.5]])
    beside_one = np.array([[0.3, 1.2]])
    assert ws.points_free(in_gap, 0.12)[0]                 # the bare disc fits (0.24 < 0.30) ...
    assert not ws.points_free(in_gap, 0.12, gap=0.10)[0]   # ... with the margin it does not
    assert ws.points_free(beside_one, 0.12, gap=0.10)[0]
    wide = Workspace.from_arena(Arena(size=(4.0, 4.0), obstacles=(
        Obstacle(((0.5, -2.0), (0.54, -2.0), (0.54, 0.0), (0.5, 0.0))),
        Obstacle(((0.5, 1.0), (0.54, 1.0), (0.54, 2.0), (0.5, 2.0))),
    )))
    assert wide.points_free(in_gap, 0.12, gap=0.10)[0]
    # a block's end 0.15 m from the fence: a 0.05 m disc between them clears both, but not with 0.10 a side
    short = Workspace.from_arena(Arena(size=(4.0, 4.0), obstacles=(
        Obstacle(((0.2, -1.0), (0.4, -1.0), (0.4, 1.85), (0.2, 1.85))),)))
    between = np.array([[0.3, 1.93]])
    assert short.points_free(between, 0.05)[0]
    assert not short.points_free(between, 0.05, gap=0.10)[0]

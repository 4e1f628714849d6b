"""Dubins paths: the vectorised closed forms against integration and a brute-force CSC search."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.planning import dubins

RHO = 0.3
coord = st.floats(-2.0, 2.0, allow_nan=False)
angle = st.floats(0.0, 2 * math.pi, allow_nan=False, exclude_max=True)
pose = st.tuples(coord, coord, angle)


def _advance(x, y, h, k, ell):
    if k == 0:
        return x + ell * RHO * np.cos(h), y + ell * RHO * np.sin(h), h
    return (x + RHO / k * (np.sin(h + k * ell) - np.sin(h)),
            y - RHO / k * (np.cos(h + k * ell) - np.cos(h)), h + k * ell)


def _miss(q0, q1, k1, k3, t):
    """Lateral miss, straight length and last-arc angle of the CSC path whose first arc is t."""
    x1, y1, h1 = _advance(q0[0], q0[1], q0[2], k1, t)
    q = np.mod((q1[2] - h1) * k3, 2 * math.pi)
    q = np.where(q > 2 * math.pi - 1e-7, 0.0, q)              # a last arc of 2pi - eps is rounding of ~0
    x2, y2, _ = _advance(q1[0], q1[1], q1[2], k3, -q)          # start of the last arc
    dx, dy = x2 - x1, y2 - y1
    return np.cos(h1) * dy - np.sin(h1) * dx, np.cos(h1) * dx + np.sin(h1) * dy, q


def brute_csc(q0, q1, n=6000):
    """Shortest curve-straight-curve path by scanning the first arc angle on a fine grid and
    bisecting the sign changes of the lateral miss (no closed forms involved)."""
    best = math.inf
    ts = np.linspace(0, 2 * math.pi, n)
    for k1 in (1, -1):
        for k3 in (1, -1):
            r, p, q = _miss(q0, q1, k1, k3, ts)
            exact = np.abs(r) < 1e-12
            cand = list(zip(ts[exact], p[exact], q[exact], strict=True))
            i = np.flatnonzero(r[:-1] * r[1:] < 0)
            lo, hi = ts[i], ts[i + 1]
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                same = (_miss(q0, q1, k1, k3, lo)[0] < 0) == (_miss(q0, q1, k1, k3, mid)[0] < 0)
                lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
            r, p, q = _miss(q0, q1, k1, k3, lo)
            cand += list(zip(lo[np.abs(r) < 1e-7], p[np.abs(r) < 1e-7], q[np.abs(r) < 1e-7], strict=True))
            for t, pp, qq in cand:
                if pp >= -1e-9:
                    best = min(best, t * RHO + max(pp, 0.0) + qq * RHO)
    return best


@settings(max_examples=30, deadline=None)
@given(pose, pose)
def test_shortest_matches_bruteforce(q0, q1):
    p = dubins.shortest(np.array([q0]), np.array([q1]), RHO)
    length = float(p.length[0])
    end = dubins.endpoint(np.array([q0]), p.types(), p.seg, RHO)[0]
    assert math.hypot(end[0] - q1[0], end[1] - q1[1]) < 1e-6
    assert abs((end[2] - q1[2] + math.pi) % (2 * math.pi) - math.pi) < 1e-6
    assert length >= math.hypot(q1[0] - q0[0], q1[1] - q0[1]) - 1e-9
    brute = brute_csc(q0, q1)
    assert length <= brute + 1e-5            # never longer than any CSC path found by brute force
    if dubins.WORDS[int(p.word[0])] in ("LSL", "RSR", "LSR", "RSL"):
        assert abs(length - brute) < 1e-5    # and equal to the best one when the winner is CSC


def test_all_words_end_at_goal_vectorised():
    rng = np.random.default_rng(0)
    m = 5000
    q0 = np.c_[rng.uniform(-2, 2, (m, 2)), rng.uniform(0, 2 * math.pi, m)]
    q1 = np.c_[rng.uniform(-2, 2, (m, 2)), rng.uniform(0, 2 * math.pi, m)]
    words = dubins.all_words(q0, q1, RHO)
    for w in range(6):
        ok = np.isfinite(words[w, :, 0])
        assert ok.any()
        end = dubins.endpoint(q0[ok], np.repeat(dubins.WORD_TYPES[w][None], ok.sum(), 0), words[w, ok], RHO)
        assert np.abs(end[:, :2] - q1[ok, :2]).max() < 1e-9
    p = dubins.shortest(q0, q1, RHO)
    assert np.allclose(p.length, np.nanmin(np.where(np.isfinite(words), words, np.nan).sum(2), 0) * RHO)
    poses = dubins.sample_poses(p, 7)
    assert np.allclose(poses[:, 0], np.c_[q0[:, :2], q0[:, 2] % (2 * math.pi)])
    assert np.abs(poses[:, -1, :2] - q1[:, :2]).max() < 1e-9
    # consecutive samples are one arc-length step apart (or less, on curves)
    step = np.hypot(*np.moveaxis(np.diff(poses[..., :2], axis=1), -1, 0))
    assert np.all(step <= p.length[:, None] / 6 + 1e-9)


def test_pieces_chain_up():
    q0, q1 = (0.0, 0.0, 0.0), (1.0, 1.0, math.pi / 2)
    ps = dubins.pieces(q0, q1, RHO)
    assert ps[0].start == q0
    assert math.hypot(ps[-1].end[0] - 1.0, ps[-1].end[1] - 1.0) < 1e-9
    for a, b in zip(ps, ps[1:], strict=False):
        assert math.hypot(a.end[0] - b.start[0], a.end[1] - b.start[1]) < 1e-9
    assert abs(sum(p.length for p in ps) - dubins.length(np.array([q0]), np.array([q1]), RHO)[0]) < 1e-9


@pytest.mark.parametrize("dx", [0.0, 6.6e-10, -6.6e-10, 1e-8])
def test_nearly_coincident_poses_give_an_empty_path_not_a_loop(dx):
    """Rounding must not turn 'already there' (within 1e-7 rad of arc) into a full 2*pi loop (found by
    hypothesis: q1 = q0 moved 6.6e-10 m along the heading)."""
    q0, q1 = np.array([[0.0, 0.0, 0.0]]), np.array([[dx, 0.0, 0.0]])
    p = dubins.shortest(q0, q1, RHO)
    assert float(p.length[0]) < 1e-6

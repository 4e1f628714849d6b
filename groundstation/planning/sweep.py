"""What a primitive sweeps besides the object: the car's Dubins paths checked densely, and the chain's
reach from the car's circle to the object.

Why: the tree checked a Dubins path at 10 poses whatever its length, so on a 4 m path the car could
"jump" a 5 cm wall or a gap narrower than itself between two samples; and a strike's chain has to
swing from the lock circle to the object through free space (a strike from one side of a wall cannot
hit an object on the other side, however close). Kim 2017 §3.7.3: the object may pass where the car
cannot; the car's path never does.
"""

from __future__ import annotations

import math

import numpy as np

from groundstation.planning import dubins
from groundstation.planning.geometry import Workspace
from groundstation.planning.models import Primitive, strike_phi
from groundstation.planning.validity import word_pieces

# m between checked poses of a Dubins path: a point check with margin m then guarantees clearance
# m - STEP/2 between samples (0.22 - 0.05 = 0.17 m > the car's 0.12 m body radius). Without obstacles
# only the walls' box matters, which a chord between two inside poses never leaves: an arc (radius 0.3 m)
# bulges at most STEP_WALLS^2 / (8 * 0.3) = 1.7 cm past its chord.
STEP = 0.10
STEP_WALLS = 0.20
CHAIN_RADIUS = 0.005     # m: the chain's half width, for the chain-sweep check


def dubins_free(ws: Workspace, paths: dubins.DubinsPaths, radius: float, extra: float = 0.0,
                min_samples: int = 10, gap: float = 0.0) -> np.ndarray:
    """True per path when a disc of `radius` (obstacles `extra` further) keeps clear at poses no more
    than STEP (no obstacles: STEP_WALLS) apart along it.

    Why buckets: `sample_poses` takes one count for a whole batch; paths are grouped by the count
    they need (powers of two), so a batch of short paths is not sampled like its longest one."""
    m = paths.q0.shape[0]
    ok = np.ones(m, bool)
    if m == 0:
        return ok
    step = STEP if ws.has_obstacles else STEP_WALLS
    need = np.maximum(min_samples, np.ceil(paths.length / step).astype(int) + 1)
    bucket = np.maximum(min_samples, 2 ** np.ceil(np.log2(np.maximum(need, 1))).astype(int))
    for n in np.unique(bucket):
        sel = np.flatnonzero(bucket == n)
        sub = dubins.DubinsPaths(paths.q0[sel], paths.rho, paths.word[sel], paths.seg[sel], paths.length[sel])
        pts = dubins.sample_poses(sub, int(n))[..., :2]
        ok[sel] = ws.points_free(pts, radius, extra, gap=gap).all(axis=1)
    return ok


def strike_centre(prim: Primitive, obj: np.ndarray, phi: np.ndarray, sense: np.ndarray) -> np.ndarray:
    """Centre (n, 2) of a strike's lock circle: `strike_reach` beside the object, on the sense's side, in
    the layout the strike is aimed along (models.strike_phi, as motion.py and Primitive.motion_path build it)."""
    s = np.broadcast_to(np.asarray(sense, float), np.shape(phi))
    off = s * prim.geometry["strike_reach"]
    if prim.motion == "strike":
        phi = strike_phi(prim.geometry, phi, s)
    obj = np.atleast_2d(obj)
    return np.column_stack([obj[:, 0] - off * np.sin(phi), obj[:, 1] + off * np.cos(phi)])


def chain_free(ws: Workspace, prim: Primitive, obj: np.ndarray, phi: np.ndarray, sense: np.ndarray,
               k: int = 12) -> np.ndarray:
    """True where the chain can reach the object from the car's circle through free space.

    Strikes: the segment from the lock circle's point nearest the object to the object's centre
    (the chain lashes across it). Wraps and winds: the segments from the object to `k` points of the
    circle the car drives round it (the chain lies on that annulus as it tightens)."""
    obj = np.atleast_2d(obj)[:, :2]
    if prim.motion in ("strike", "hook_strike"):
        c = strike_centre(prim, obj, phi, sense)
        d = obj - c
        u = d / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)[:, None]
        near = c + prim.geometry["strike_radius"] * u
        return ws.segments_free(near, obj, CHAIN_RADIUS)
    g = prim.geometry
    rad = g["wind_radius"] if prim.motion in ("hook_tow", "snare_drag") else g["wrap_radius"]
    ang = np.linspace(0.0, 2.0 * math.pi, k, endpoint=False)
    ring = obj[:, None, :] + rad * np.stack([np.cos(ang), np.sin(ang)], axis=-1)[None]
    return ws.segments_free(np.broadcast_to(obj[:, None, :], ring.shape), ring, CHAIN_RADIUS).all(axis=1)


def clear_words(ws: Workspace, paths: dubins.DubinsPaths, radius: float, extra: float = 0.0,
                min_samples: int = 10, gap: float = 0.0) -> tuple[np.ndarray, dubins.DubinsPaths]:
    """(free per path, the paths) where a path that collides is replaced by the shortest of its other
    Dubins words that keeps clear (`dubins_free`), if one does.

    Why: the shortest word from a car beside a wall often loops through it while a longer word does
    not, and the executive drives the shortest clear word anyway (validity.clear_path); judging u- by
    the shortest word alone refused a passage's one-strike plan whose approach lies 0.3 m from the
    fence and sent the object round the arena instead."""
    ok = dubins_free(ws, paths, radius, extra, min_samples, gap)
    bad = np.flatnonzero(~ok)
    if bad.size == 0:
        return ok, paths
    word, seg, length = paths.word.copy(), paths.seg.copy(), paths.length.copy()
    q0 = paths.q0[bad]
    q1 = dubins.endpoint(q0, dubins.WORD_TYPES[paths.word[bad]], paths.seg[bad], paths.rho)
    words = dubins.all_words(q0, q1, paths.rho)                            # (6, k, 3)
    total = words.sum(axis=2) * paths.rho                                 # (6, k), inf where none
    left = np.ones(bad.size, bool)
    for rank in range(1, 6):                                              # the shortest is rank 0
        w = np.argsort(total, axis=0)[rank]
        cand = left & np.isfinite(total[w, np.arange(bad.size)])
        if not cand.any():
            continue
        c = np.flatnonzero(cand)
        trial = dubins.DubinsPaths(q0[c], paths.rho, w[c], words[w[c], c], total[w[c], c])
        free = dubins_free(ws, trial, radius, extra, min_samples, gap)
        hit = c[free]
        word[bad[hit]], seg[bad[hit]], length[bad[hit]] = w[hit], words[w[hit], hit], total[w[hit], hit]
        ok[bad[hit]] = True
        left[hit] = False
        if not left.any():
            break
    return ok, dubins.DubinsPaths(paths.q0, paths.rho, word, seg, length)


def clear_pieces(ws: Workspace, q0, q1, rho: float, radius: float, extra: float = 0.0) -> list[dubins.Piece]:
    """The u- the tree validated from q0 to q1 (`clear_words`: the shortest word that keeps clear, else
    the shortest) as LINE/ARC pieces, for the plan's steps and plots."""
    a, b = np.asarray(q0, float)[None], np.asarray(q1, float)[None]
    if math.dist(a[0, :2], b[0, :2]) < 1e-3 and abs((a[0, 2] - b[0, 2] + math.pi) % (2 * math.pi) - math.pi) < 1e-3:
        return []
    _, path = clear_words(ws, dubins.shortest(a, b, rho), radius, extra)
    return word_pieces(tuple(a[0]), path.types()[0], path.seg[0], rho)

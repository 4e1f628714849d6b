"""Dubins paths (§3.3.1: every robot motion is a Dubins path), vectorised over many queries.

The shortest of the six words LSL, RSR, LSR, RSL, RLR, LRL (Shkel & Lumelsky 2001 closed forms) for
arrays of start poses q0 (m, 3) and goal poses q1 (m, 3) with turning radius rho. Segment types are
+1 (left, CCW), 0 (straight), -1 (right, CW); segment lengths are normalised (divide by rho).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi
ARC_EPS = 1e-7          # rad: arc angles this close to a full turn are rounding noise
WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
WORD_TYPES = np.array([[1, 0, 1], [-1, 0, -1], [1, 0, -1], [-1, 0, 1], [-1, 1, -1], [1, -1, 1]], dtype=np.int8)


def _mod(a):
    return np.mod(a, TWO_PI)


@dataclass(frozen=True)
class DubinsPaths:
    """Shortest paths for m queries: word index into WORDS, normalised segment lengths, total length (m)."""

    q0: np.ndarray
    rho: float
    word: np.ndarray      # (m,) int
    seg: np.ndarray       # (m, 3) normalised segment lengths
    length: np.ndarray    # (m,) metres

    def types(self) -> np.ndarray:
        return WORD_TYPES[self.word]


def all_words(q0: np.ndarray, q1: np.ndarray, rho: float) -> np.ndarray:
    """Normalised (t, p, q) for every word: array (6, m, 3), inf where a word does not exist."""
    q0 = np.atleast_2d(np.asarray(q0, float))
    q1 = np.atleast_2d(np.asarray(q1, float))
    dx, dy = q1[:, 0] - q0[:, 0], q1[:, 1] - q0[:, 1]
    d = np.hypot(dx, dy) / rho
    th = _mod(np.arctan2(dy, dx))
    a = _mod(q0[:, 2] - th)
    b = _mod(q1[:, 2] - th)
    sa, sb, ca, cb = np.sin(a), np.sin(b), np.cos(a), np.cos(b)
    cab = np.cos(a - b)
    m = q0.shape[0]
    out = np.full((6, m, 3), np.inf)
    with np.errstate(invalid="ignore"):
        # LSL
        p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
        t1 = np.arctan2(cb - ca, d + sa - sb)
        _put(out, 0, p2 >= 0, _mod(t1 - a), np.sqrt(np.abs(p2)), _mod(b - t1))
        # RSR
        p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
        t1 = np.arctan2(ca - cb, d - sa + sb)
        _put(out, 1, p2 >= 0, _mod(a - t1), np.sqrt(np.abs(p2)), _mod(t1 - b))
        # LSR
        p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
        p = np.sqrt(np.abs(p2))
        t0 = np.arctan2(-ca - cb, d + sa + sb) - np.arctan2(-2.0, p)
        _put(out, 2, p2 >= 0, _mod(t0 - a), p, _mod(t0 - b))
        # RSL
        p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
        p = np.sqrt(np.abs(p2))
        t0 = np.arctan2(ca + cb, d - sa - sb) - np.arctan2(2.0, p)
        _put(out, 3, p2 >= 0, _mod(a - t0), p, _mod(b - t0))
        # RLR
        c = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
        ph = np.arctan2(ca - cb, d - sa + sb)
        p = _mod(TWO_PI - np.arccos(np.clip(c, -1, 1)))
        t = _mod(a - ph + _mod(p / 2))
        _put(out, 4, np.abs(c) <= 1, t, p, _mod(a - b - t + _mod(p)))
        # LRL
        c = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
        ph = np.arctan2(ca - cb, d + sa - sb)
        p = _mod(TWO_PI - np.arccos(np.clip(c, -1, 1)))
        t = _mod(-a - ph + p / 2)
        _put(out, 5, np.abs(c) <= 1, t, p, _mod(_mod(b) - a - t + _mod(p)))
    return out


def _put(out: np.ndarray, word: int, ok: np.ndarray, t: np.ndarray, p: np.ndarray, q: np.ndarray) -> None:
    """Store one word's (t, p, q) where it exists (`out` holds inf elsewhere).

    An arc of 2pi - eps is rounding of an arc of ~0 (start and end nearly coincide): not a full loop;
    p is an arc only in RLR and LRL. Why columns: no stacked copy and boolean row scatter per word."""
    for j, v in enumerate((t, p, q)):
        if j != 1 or word >= 4:
            v = np.where((v > TWO_PI - ARC_EPS) & (v < TWO_PI), 0.0, v)
        out[word, :, j] = np.where(ok, v, np.inf)


def shortest(q0: np.ndarray, q1: np.ndarray, rho: float) -> DubinsPaths:
    """The shortest Dubins path for each of m (q0, q1) pairs."""
    q0 = np.atleast_2d(np.asarray(q0, float))
    words = all_words(q0, q1, rho)
    q1 = np.atleast_2d(np.asarray(q1, float))
    same = (np.hypot(q1[:, 0] - q0[:, 0], q1[:, 1] - q0[:, 1]) < 1e-12) & \
        (np.abs(np.mod(q1[:, 2] - q0[:, 2] + math.pi, TWO_PI) - math.pi) < 1e-12)
    words[0, same] = 0.0                          # already there: the empty path (closed forms give a loop)
    total = words.sum(axis=2)                     # (6, m)
    w = np.argmin(total, axis=0)
    idx = np.arange(q0.shape[0])
    return DubinsPaths(q0=q0, rho=rho, word=w, seg=words[w, idx], length=total[w, idx] * rho)


def length(q0: np.ndarray, q1: np.ndarray, rho: float) -> np.ndarray:
    """Shortest Dubins path lengths (m,) in metres."""
    return shortest(q0, q1, rho).length


def advance(x, y, h, kind, ell, rho):
    """Pose after driving normalised length ell on a segment of type kind (+1 L, 0 S, -1 R).

    Why the branches: a segment is usually all arcs (a word's first and last) or all lines, and the
    sines and cosines are the cost; each pose is computed by exactly the same expression either way."""
    straight = kind == 0
    ch, sh = np.cos(h), np.sin(h)
    if not np.any(straight):
        k = np.where(straight, 1.0, kind)
        hk = h + k * ell
        return x + rho / k * (np.sin(hk) - sh), y - rho / k * (np.cos(hk) - ch), h + kind * ell
    if np.all(straight):
        shape = np.broadcast_shapes(np.shape(x), np.shape(y), np.shape(kind), np.shape(ell), np.shape(h))
        return _full(x + ell * rho * ch, shape), _full(y + ell * rho * sh, shape), np.array(np.broadcast_to(h, shape))
    k = np.where(straight, 1.0, kind)
    hk = h + k * ell
    nx = np.where(straight, x + ell * rho * ch, x + rho / k * (np.sin(hk) - sh))
    ny = np.where(straight, y + ell * rho * sh, y - rho / k * (np.cos(hk) - ch))
    nh = np.where(straight, h, h + kind * ell)
    return nx, ny, nh


def _full(a, shape: tuple[int, ...]):
    """`a` broadcast to `shape` as a fresh array (what np.where over the broadcast operands returns)."""
    return a if np.shape(a) == shape else np.array(np.broadcast_to(a, shape))


def sample_poses(paths: DubinsPaths, n: int) -> np.ndarray:
    """Poses (m, n, 3) at n evenly spaced arc lengths from start (inclusive) to end (inclusive)."""
    m = paths.q0.shape[0]
    types = paths.types().astype(float)                        # (m, 3)
    s = np.linspace(0.0, 1.0, n)[None, :] * (paths.length / paths.rho)[:, None]   # normalised arc length
    x = np.repeat(paths.q0[:, 0:1], n, 1)
    y = np.repeat(paths.q0[:, 1:2], n, 1)
    h = np.repeat(paths.q0[:, 2:3], n, 1)
    remaining = s
    for i in range(3):
        ell = np.minimum(remaining, paths.seg[:, i:i + 1])
        x, y, h = advance(x, y, h, types[:, i:i + 1], ell, paths.rho)
        remaining = np.maximum(remaining - paths.seg[:, i:i + 1], 0.0)
    out = np.empty((m, n, 3))
    out[..., 0], out[..., 1], out[..., 2] = x, y, _mod(h)
    return out


def endpoint(q0: np.ndarray, types: np.ndarray, seg: np.ndarray, rho: float) -> np.ndarray:
    """Integrate a word (types (m,3), normalised lengths (m,3)) from q0: its end poses (m, 3)."""
    q0 = np.atleast_2d(q0)
    x, y, h = q0[:, 0], q0[:, 1], q0[:, 2]
    for i in range(3):
        x, y, h = advance(x, y, h, types[:, i].astype(float), seg[:, i], rho)
    return np.stack([x, y, _mod(h)], -1)


@dataclass(frozen=True)
class Piece:
    """One piece of a single Dubins path, ready to become a LINE or ARC motion-script segment."""

    kind: str                       # "LINE" or "ARC"
    length: float                   # metres
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    centre: tuple[float, float] | None = None
    sweep: float = 0.0              # rad, + CCW (ARC only)


def pieces(q0, q1, rho: float) -> list[Piece]:
    """The shortest path from one pose to another as LINE/ARC pieces (zero-length pieces dropped)."""
    p = shortest(np.asarray(q0, float)[None], np.asarray(q1, float)[None], rho)
    types = p.types()[0]
    x, y, h = (float(v) for v in p.q0[0])
    out: list[Piece] = []
    for i in range(3):
        ell = float(p.seg[0, i])
        k = int(types[i])
        nx, ny, nh = (float(v) for v in advance(np.array(x), np.array(y), np.array(h), np.array(k), ell, rho))
        if ell * rho > 1e-9:
            if k == 0:
                out.append(Piece("LINE", ell * rho, (x, y, h % TWO_PI), (nx, ny, nh % TWO_PI)))
            else:
                cx, cy = x - k * rho * math.sin(h), y + k * rho * math.cos(h)
                out.append(Piece("ARC", ell * rho, (x, y, h % TWO_PI), (nx, ny, nh % TWO_PI), (cx, cy), k * ell))
        x, y, h = nx, ny, nh
    return out

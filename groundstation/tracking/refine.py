"""Sub-pixel corner refinement by fitting the four edges of each tag's black square.

cv2.aruco's corners on small tags (14-40 px) are off by 0.6-1 px rms even on clean images (its
polygon fit and cornerSubPix have only a thin quiet zone to work with); fitting a line to each
edge through many half-level crossings along the edge normal and intersecting neighbouring lines
brings that to ~0.1 px (measured in tests/tracking/test_detect.py and bench/tracking.py). All tags
of a frame are refined in one vectorised pass (one `cv2.remap`).
"""

from __future__ import annotations

import cv2
import numpy as np

_T = np.linspace(0.12, 0.88, 12)            # positions along each edge
_NS = 21                                    # samples along the outward normal


def refine_many(gray: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Refined corners for (N, 4, 2) input; a tag whose fit is unreliable keeps its input corners."""
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    N = len(c)
    if N == 0:
        return c.copy()
    a, b = c, np.roll(c, -1, axis=1)                        # edge k runs corner k -> k+1
    d = b - a
    L = np.linalg.norm(d, axis=2)                           # (N, 4)
    u = d / np.maximum(L, 1e-9)[..., None]
    n = np.stack([u[..., 1], -u[..., 0]], axis=2)
    mid = (a + b) / 2
    centre = c.mean(axis=1, keepdims=True)
    flip = np.sum((mid - centre) * n, axis=2) < 0
    n[flip] *= -1                                           # outward normals
    # Search +-reach px: up to 2.5, but within ~1.3 cells so the profile stays on border/quiet zone.
    reach = np.clip(L.mean(axis=1) / 8 * 1.3, 1.0, 2.5)     # (N,)
    S = np.linspace(-1.0, 1.0, _NS)[None, :] * reach[:, None]  # (N, NS)
    base = a[:, :, None, :] + _T[None, None, :, None] * d[:, :, None, :]          # (N,4,T,2)
    pts = base[:, :, :, None, :] + S[:, None, None, :, None] * n[:, :, None, None, :]  # (N,4,T,NS,2)
    mx = pts[..., 0].reshape(-1, _NS).astype(np.float32)
    my = pts[..., 1].reshape(-1, _NS).astype(np.float32)
    prof = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
    # Edge = where the profile rises through halfway between the dark border and the white quiet
    # zone, taking the crossing nearest the steepest rise (a gradient peak is flat after interpolation).
    g = np.diff(prof, axis=1)
    k = np.argmax(g, axis=1)
    zero = _NS // 2
    lo = prof[:, : zero + 1].min(axis=1)
    hi = prof[:, zero:].max(axis=1)
    half = (lo + hi) / 2
    cross = (prof[:, :-1] <= half[:, None]) & (prof[:, 1:] > half[:, None])
    idx = np.arange(g.shape[1])
    j = np.argmin(np.where(cross, np.abs(idx[None, :] - k[:, None]), 10**6), axis=1)
    rows = np.arange(len(j))
    ok = cross[rows, j] & (hi - lo > 25)
    p0, p1 = prof[rows, j], prof[rows, j + 1]
    frac = np.clip((half - p0) / np.where(p1 > p0, p1 - p0, 1.0), 0.0, 1.0)
    step = (S[:, 1] - S[:, 0])
    off = (S[:, :1] + (j + frac).reshape(N, -1) * step[:, None]).reshape(N, 4, len(_T))
    ok = ok.reshape(N, 4, len(_T))
    P = base + off[..., None] * n[:, :, None, :]            # edge points (N,4,T,2)
    good = ok.sum(axis=2) >= 5                              # (N,4)
    m, dirv, w = _fit_lines(P, ok)
    # one outlier pass: drop points more than 0.5 px off the first fit
    resid = np.abs(np.sum((P - m[:, :, None, :]) * _perp(dirv)[:, :, None, :], axis=3))
    ok2 = ok & (resid < 0.5)
    good &= ok2.sum(axis=2) >= 5
    m, dirv, _ = _fit_lines(P, ok2)
    out = c.copy()
    p1, d1 = np.roll(m, 1, axis=1), np.roll(dirv, 1, axis=1)   # edge k-1 ends at corner k
    p2, d2 = m, dirv
    det = d1[..., 0] * (-d2[..., 1]) - (-d2[..., 0]) * d1[..., 1]
    rhs = p2 - p1
    s = (rhs[..., 0] * (-d2[..., 1]) - (-d2[..., 0]) * rhs[..., 1]) / np.where(np.abs(det) > 1e-6, det, 1.0)
    x = p1 + s[..., None] * d1
    valid = good.all(axis=1) & (np.abs(det) > 1e-6).all(axis=1) & (np.max(np.linalg.norm(x - c, axis=2), axis=1) < 2.0)
    valid &= (L.min(axis=1) >= 6)
    out[valid] = x[valid]
    return out


def refine_corners(gray: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Refined (4, 2) corners of one tag (OpenCV order, full-frame pixels)."""
    return refine_many(gray, np.asarray(corners)[None])[0]


def _perp(v: np.ndarray) -> np.ndarray:
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def _fit_lines(P: np.ndarray, w: np.ndarray):
    """Total-least-squares line per (tag, edge) through weighted points: (mean, unit direction, count)."""
    wf = w.astype(np.float64)
    cnt = np.maximum(wf.sum(axis=2), 1.0)
    m = (P * wf[..., None]).sum(axis=2) / cnt[..., None]
    D = (P - m[:, :, None, :]) * wf[..., None]
    sxx = (D[..., 0] ** 2).sum(axis=2)
    syy = (D[..., 1] ** 2).sum(axis=2)
    sxy = (D[..., 0] * D[..., 1]).sum(axis=2)
    ang = 0.5 * np.arctan2(2 * sxy, sxx - syy)              # principal axis of the scatter
    return m, np.stack([np.cos(ang), np.sin(ang)], axis=-1), cnt

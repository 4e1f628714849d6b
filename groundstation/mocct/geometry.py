"""Plane geometry for MOCCT: hull perimeters (skimming cost), segment/polygon tests (feasibility)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from groundstation.geometry import Point


def dist(a: Point, b: Point) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def hull_perimeter(points: Sequence[Point]) -> float:
    """Perimeter of the convex hull (degenerate sets: twice the longest extent)."""
    pts = np.unique(np.asarray(points, dtype=float).reshape(-1, 2), axis=0)
    if len(pts) < 2:
        return 0.0
    if len(pts) >= 3:
        try:
            hull = ConvexHull(pts)
            return float(hull.area)  # in 2-D, `area` is the perimeter
        except QhullError:
            pass  # collinear
    d = pts[:, None, :] - pts[None, :, :]
    return float(2 * np.sqrt((d**2).sum(-1)).max())


def hull_polygon(points: Sequence[Point]) -> list[Point]:
    pts = np.unique(np.asarray(points, dtype=float).reshape(-1, 2), axis=0)
    if len(pts) >= 3:
        try:
            hull = ConvexHull(pts)
            return [tuple(map(float, pts[i])) for i in hull.vertices]
        except QhullError:
            pass
    return [tuple(map(float, p)) for p in pts]


def _orient(a: Point, b: Point, c: Point) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def segments_cross(p1: Point, p2: Point, q1: Point, q2: Point) -> bool:
    d1, d2 = _orient(q1, q2, p1), _orient(q1, q2, p2)
    d3, d4 = _orient(p1, p2, q1), _orient(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 * d2 < 0 and d3 * d4 < 0:
        return True
    return any(
        abs(o) < 1e-12 and _on(s, e, p)
        for o, s, e, p in ((d1, q1, q2, p1), (d2, q1, q2, p2), (d3, p1, p2, q1), (d4, p1, p2, q2))
    )


def _on(a: Point, b: Point, p: Point) -> bool:
    return min(a[0], b[0]) - 1e-12 <= p[0] <= max(a[0], b[0]) + 1e-12 and \
        min(a[1], b[1]) - 1e-12 <= p[1] <= max(a[1], b[1]) + 1e-12


def point_in_polygon(p: Point, poly: Sequence[Point]) -> bool:
    inside = False
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        if (a[1] > p[1]) != (b[1] > p[1]):
            x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
            if x > p[0]:
                inside = not inside
    return inside


def point_segment_distance(p: Point, a: Point, b: Point) -> float:
    ax, ay = b[0] - a[0], b[1] - a[1]
    L2 = ax * ax + ay * ay
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay) / L2))
    return math.hypot(p[0] - a[0] - t * ax, p[1] - a[1] - t * ay)


def segment_hits_polygon(a: Point, b: Point, poly: Sequence[Point], clearance: float = 0.0) -> bool:
    """True if segment ab passes through (or within `clearance` of) the polygon."""
    if point_in_polygon(a, poly) or point_in_polygon(b, poly):
        return True
    n = len(poly)
    for i in range(n):
        q1, q2 = poly[i], poly[(i + 1) % n]
        if segments_cross(a, b, q1, q2):
            return True
        if clearance > 0 and (
            point_segment_distance(q1, a, b) < clearance
            or point_segment_distance(a, q1, q2) < clearance
            or point_segment_distance(b, q1, q2) < clearance
        ):
            return True
    return False


def disc_hits_polygon(c: Point, r: float, poly: Sequence[Point]) -> bool:
    if point_in_polygon(c, poly):
        return True
    n = len(poly)
    return any(point_segment_distance(c, poly[i], poly[(i + 1) % n]) < r for i in range(n))


def region_distance(p: Point, region: Sequence[Point]) -> float:
    """Distance from p to a convex region given by its hull vertices (0 inside)."""
    if len(region) == 1:
        return dist(p, region[0])
    if len(region) >= 3 and point_in_polygon(p, region):
        return 0.0
    n = len(region)
    return min(point_segment_distance(p, region[i], region[(i + 1) % n]) for i in range(n))

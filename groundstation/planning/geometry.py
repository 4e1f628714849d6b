"""Collision geometry for the planner: arena walls and static polygon obstacles, vectorised.

Discs (object, robot body) are checked as points against obstacles inflated by a margin: a point is
in collision when it lies inside a polygon or closer than `margin` to one of its edges, or closer
than `margin` to the arena wall. Swept discs are segments checked the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.scenario import Arena


@dataclass(frozen=True)
class Workspace:
    """Arena half sizes and obstacle edges as arrays (a: start points (E, 2), b: end points, poly id)."""

    half: tuple[float, float]
    a: np.ndarray
    b: np.ndarray
    poly: np.ndarray
    polygons: tuple[np.ndarray, ...]

    @classmethod
    def from_arena(cls, arena: Arena) -> Workspace:
        polys = tuple(np.asarray(o.polygon, float) for o in arena.obstacles)
        if polys:
            a = np.concatenate(polys)
            b = np.concatenate([np.roll(p, -1, axis=0) for p in polys])
            pid = np.concatenate([np.full(len(p), i) for i, p in enumerate(polys)])
        else:
            a = b = np.zeros((0, 2))
            pid = np.zeros(0, int)
        return cls(half=(arena.size[0] / 2, arena.size[1] / 2), a=a, b=b, poly=pid, polygons=polys)

    @property
    def has_obstacles(self) -> bool:
        return len(self.polygons) > 0

    def in_arena(self, pts: np.ndarray, margin: float) -> np.ndarray:
        return (np.abs(pts[..., 0]) <= self.half[0] - margin) & (np.abs(pts[..., 1]) <= self.half[1] - margin)

    def inside_obstacle(self, pts: np.ndarray) -> np.ndarray:
        """Even-odd point-in-polygon over all polygons: bool array of pts.shape[:-1]."""
        flat = pts.reshape(-1, 2)
        hit = np.zeros(flat.shape[0], bool)
        for poly in self.polygons:
            x, y = flat[:, 0:1], flat[:, 1:2]
            x0, y0 = poly[:, 0][None], poly[:, 1][None]
            x1, y1 = np.roll(poly[:, 0], -1)[None], np.roll(poly[:, 1], -1)[None]
            cross = (y0 > y) != (y1 > y)
            with np.errstate(divide="ignore", invalid="ignore"):
                xi = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
            hit |= (np.count_nonzero(cross & (x < xi), axis=1) % 2) == 1
        return hit.reshape(pts.shape[:-1])

    def _near_boxes(self, lo: np.ndarray, hi: np.ndarray, margin: float) -> np.ndarray:
        """Broad phase: True where the box [lo, hi] comes within `margin` of some obstacle's box."""
        blo = np.min(np.stack([self.a, self.b]), axis=0)
        bhi = np.max(np.stack([self.a, self.b]), axis=0)
        plo = np.array([blo[self.poly == i].min(0) for i in range(len(self.polygons))]) - margin
        phi = np.array([bhi[self.poly == i].max(0) for i in range(len(self.polygons))]) + margin
        hit = (lo[:, None, :] <= phi[None]) & (hi[:, None, :] >= plo[None])
        return hit.all(axis=2).any(axis=1)

    def points_free(self, pts: np.ndarray, margin: float, extra: float = 0.0, walls: bool = True,
                    gap: float = 0.0) -> np.ndarray:
        """True where a disc of radius `margin` centred at pts touches neither wall (unless `walls` is
        False) nor obstacle; obstacles (not walls) are kept `extra` further away. With `gap` > 0 the
        disc of radius `margin + gap` may not touch two things at once (two obstacles, or an obstacle
        and a wall): a passage narrower than the body plus `gap` on each side is refused, while one
        obstacle may still be passed close by."""
        ok = self.in_arena(pts, margin) if walls else np.ones(pts.shape[:-1], bool)
        if not self.has_obstacles:
            return ok
        flat = pts.reshape(-1, 2)
        out = ok.reshape(-1).copy()
        reach = max(margin + extra, margin + gap)
        idx = np.flatnonzero(self._near_boxes(flat, flat, reach))
        if idx.size:
            sub = flat[idx]
            per_edge = _point_segment_distance(sub[:, None, :], self.a[None], self.b[None])
            out[idx] &= (per_edge.min(axis=1) > margin + extra) & ~self.inside_obstacle(sub)
            if gap > 0.0:
                starts = np.flatnonzero(np.r_[True, self.poly[1:] != self.poly[:-1]])
                per_poly = np.minimum.reduceat(per_edge, starts, axis=1)          # (n, polygons)
                touching = (per_poly < margin + gap).sum(axis=1) + ~self.in_arena(sub, margin + gap)
                out[idx] &= touching < 2
        return out.reshape(pts.shape[:-1])

    def segments_free(self, p: np.ndarray, q: np.ndarray, margin: float | np.ndarray,
                      extra: float | np.ndarray = 0.0) -> np.ndarray:
        """True where a disc of radius `margin` swept from p to q stays clear (shape p.shape[:-1]);
        obstacles (not walls) are kept `extra` further away. Both may be arrays of that shape."""
        ok = self.in_arena(p, margin) & self.in_arena(q, margin)
        if not self.has_obstacles:
            return ok
        shape = p.shape[:-1]
        m = np.broadcast_to(np.asarray(margin, float) + np.asarray(extra, float), shape).reshape(-1)
        fp, fq = p.reshape(-1, 2), q.reshape(-1, 2)
        out = ok.reshape(-1).copy()
        idx = np.flatnonzero(self._near_boxes(np.minimum(fp, fq), np.maximum(fp, fq), float(m.max(initial=0.0))))
        chunk = max(1, 2_000_000 // max(1, len(self.a)))
        for s in range(0, idx.size, chunk):
            sl = idx[s:s + chunk]
            d = _segment_segment_distance(fp[sl, None], fq[sl, None], self.a[None], self.b[None]).min(axis=1)
            out[sl] &= (d > m[sl]) & ~self.inside_obstacle(fp[sl])
        return out.reshape(shape)

    def departure_margins(self, p: np.ndarray, radius: float, extra: float) -> tuple[np.ndarray, np.ndarray]:
        """(margin, extra) for `segments_free` of discs of `radius` leaving the points p.

        Why: an object pressed against a wall or an obstacle (a strike can put it there) overlaps
        the inflated boundary, so every move from it would count as a collision and no plan could
        take it away; a disc may always move as long as it gets no closer than where it starts."""
        room = self.clearance_bound(p)
        near = room < radius + extra + 1e-3          # only these can need less than (radius, extra)
        if near.any():
            room[near] = self.clearance(p[near])
        room = room - 1e-3
        return np.minimum(radius, room), np.clip(room - radius, 0.0, extra)

    def clearance_bound(self, pts: np.ndarray, walls: bool = True) -> np.ndarray:
        """A cheap lower bound of `clearance`: the distance to the nearest wall (unless `walls` is False)
        or obstacle bounding box.

        Why: screening many swept points for the few that pass near something (a polygon lies inside
        its box, so nothing is nearer than the box)."""
        wall = np.minimum(self.half[0] - np.abs(pts[..., 0]), self.half[1] - np.abs(pts[..., 1])) if walls \
            else np.full(pts.shape[:-1], np.inf)
        for poly in self.polygons:
            lo, hi = poly.min(axis=0), poly.max(axis=0)
            dx = np.maximum(np.maximum(lo[0] - pts[..., 0], pts[..., 0] - hi[0]), 0.0)
            dy = np.maximum(np.maximum(lo[1] - pts[..., 1], pts[..., 1] - hi[1]), 0.0)
            wall = np.minimum(wall, np.hypot(dx, dy))
        return wall

    def clearance(self, pts: np.ndarray) -> np.ndarray:
        """Distance from each point to the nearest wall or obstacle edge (negative inside obstacles)."""
        wall = np.minimum(self.half[0] - np.abs(pts[..., 0]), self.half[1] - np.abs(pts[..., 1]))
        if not self.has_obstacles:
            return wall
        flat = pts.reshape(-1, 2)
        d = _point_segment_distance(flat[:, None, :], self.a[None], self.b[None]).min(axis=1).reshape(pts.shape[:-1])
        d = np.where(self.inside_obstacle(pts), -d, d)
        return np.minimum(wall, d)


def _point_segment_distance(p, a, b):
    ab = b - a
    ap = p - a
    den = np.maximum((ab * ab).sum(-1), 1e-18)
    t = np.clip((ap * ab).sum(-1) / den, 0.0, 1.0)
    c = a + t[..., None] * ab
    return np.hypot(p[..., 0] - c[..., 0], p[..., 1] - c[..., 1])


def _cross(o, a, b):
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def _segment_segment_distance(p, q, a, b):
    d1 = _cross(a, b, p)
    d2 = _cross(a, b, q)
    d3 = _cross(p, q, a)
    d4 = _cross(p, q, b)
    hit = (d1 * d2 < 0) & (d3 * d4 < 0)
    d = np.minimum(np.minimum(_point_segment_distance(p, a, b), _point_segment_distance(q, a, b)),
                   np.minimum(_point_segment_distance(a, p, q), _point_segment_distance(b, p, q)))
    return np.where(hit, 0.0, d)

"""Top-down pictures of the HIL world (PNG snapshots, optional MP4), drawn with OpenCV.

OpenCV rather than matplotlib because a frame takes about a millisecond, so a video of a whole
run costs little next to the physics.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pymunk

from groundstation.errors import BadInput
from hil.world import World

_ROBOT_COLOURS = [(200, 90, 30), (30, 140, 220), (60, 170, 60), (160, 60, 180)]   # BGR


class TopDownView:
    """Renders `world` at `px_per_m`; keeps object trajectories between calls."""

    def __init__(self, world: World, px_per_m: float = 150.0, margin: float = 0.1):
        if px_per_m <= 0:
            raise BadInput(f"px_per_m must be > 0, got {px_per_m}")
        self.world = world
        self.scale = px_per_m
        w, h = world.scenario.arena.size
        self.half = (w / 2 + margin, h / 2 + margin)
        self.size = (int(round(2 * self.half[0] * px_per_m)) // 2 * 2, int(round(2 * self.half[1] * px_per_m)) // 2 * 2)
        self._obj_trails: dict[str, list[tuple[float, float]]] = {oid: [] for oid in world.objects}
        self._writer: cv2.VideoWriter | None = None

    def _px(self, x: float, y: float) -> tuple[int, int]:
        return (int(round((x + self.half[0]) * self.scale)), int(round((self.half[1] - y) * self.scale)))

    def _pts(self, pts) -> np.ndarray:
        return np.array([self._px(float(x), float(y)) for x, y in pts], dtype=np.int32)

    def record(self) -> None:
        """Sample object positions for the trajectory lines (call every frame or so)."""
        for oid, b in self.world.objects.items():
            self._obj_trails[oid].append((b.position.x, b.position.y))

    def render(self) -> np.ndarray:
        """BGR image of the arena, obstacles, goals, trails, objects, tails and cars."""
        self.record()
        w = self.world
        img = np.full((self.size[1], self.size[0], 3), 245, np.uint8)
        aw, ah = w.scenario.arena.size
        cv2.rectangle(img, self._px(-aw / 2, ah / 2), self._px(aw / 2, -ah / 2), (40, 40, 40), 2)
        for ob in w.scenario.arena.obstacles:
            cv2.fillPoly(img, [self._pts(ob.polygon)], (90, 90, 90))
        for g in w.scenario.goals:
            c = self._px(*g.position)
            cv2.circle(img, c, max(2, int(g.radius * self.scale)), (60, 180, 60), 2)
            cv2.putText(img, g.id, (c[0] + 4, c[1] - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (60, 140, 60), 1)
        for tr in self._obj_trails.values():
            if len(tr) > 1:
                cv2.polylines(img, [self._pts(tr)], False, (180, 120, 220), 1)
        for k, car in enumerate(w.cars.values()):
            col = _ROBOT_COLOURS[k % len(_ROBOT_COLOURS)]
            tr = [(x, y) for _, x, y in car.trail]
            if len(tr) > 1:
                cv2.polylines(img, [self._pts(tr)], False, tuple(int(c * 0.5 + 127) for c in col), 1)
        for oid, b in w.objects.items():
            for s in b.shapes:
                self._draw_shape(img, s, (60, 60, 220))
            cv2.putText(img, oid, self._px(b.position.x + 0.08, b.position.y + 0.08),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.35, (40, 40, 160), 1)
        for k, (rid, car) in enumerate(w.cars.items()):
            col = _ROBOT_COLOURS[k % len(_ROBOT_COLOURS)]
            chain = w.chain(rid)
            cv2.polylines(img, [self._pts(chain)], False, (30, 30, 30), max(1, int(0.012 * self.scale)))
            cv2.circle(img, self._px(*chain[-1]), max(2, int(0.015 * self.scale)),
                       (0, 0, 255) if w.hall(rid) else (0, 140, 255), -1)
            for s in car.body.shapes:
                self._draw_shape(img, s, col)
            b = car.body
            nose = b.local_to_world((w.params.car_length / 2, 0))
            cv2.line(img, self._px(*b.position), self._px(*nose), (255, 255, 255), 2)
            cv2.putText(img, rid, self._px(b.position.x + 0.1, b.position.y - 0.1),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.4, col, 1)
        cv2.putText(img, f"t = {w.time:6.2f} s", (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
        return img

    def _draw_shape(self, img: np.ndarray, s: pymunk.Shape, col) -> None:
        b = s.body
        if isinstance(s, pymunk.Circle):
            c = b.local_to_world(s.offset)
            cv2.circle(img, self._px(c.x, c.y), max(1, int(s.radius * self.scale)), col, -1)
            e = b.local_to_world((s.offset.x + s.radius * math.cos(0), s.offset.y))
            cv2.line(img, self._px(c.x, c.y), self._px(e.x, e.y), (255, 255, 255), 1)
        elif isinstance(s, pymunk.Poly):
            pts = [b.local_to_world(v) for v in s.get_vertices()]
            cv2.fillPoly(img, [self._pts(pts)], col)

    def save_png(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(path), self.render()):
            raise BadInput(f"cannot write PNG {path}; check the folder exists and is writable")
        return path

    def open_video(self, path: str | Path, fps: float = 30.0) -> None:
        """Start an MP4 (mp4v); then call `frame()` at each video frame and `close()` at the end."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, self.size)
        if not self._writer.isOpened():
            self._writer = None
            raise BadInput(f"cannot open video {path} for writing (OpenCV mp4v); try a .avi path or PNGs")

    def frame(self) -> None:
        if self._writer is not None:
            self._writer.write(self.render())

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None


def snapshot(world: World, path: str | Path, px_per_m: float = 150.0) -> Path:
    """One PNG of the world now."""
    return TopDownView(world, px_per_m).save_png(path)

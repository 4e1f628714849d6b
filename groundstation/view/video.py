"""`tailbot view RUN_DIR --export FILE.mp4`: a top-down video of a run from its records.

Why from the records (not physics): the same for a lab run and a simulated one, and it needs no
simulator; OpenCV (already a dependency) writes mp4v at about a millisecond a frame.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from groundstation.errors import BadInput

CARS = [(200, 90, 30), (30, 140, 220), (60, 170, 60), (160, 60, 180)]   # BGR


class Frame:
    """Arena coordinates (metres, y up) to pixels."""

    def __init__(self, scene: dict[str, Any], px_per_m: float, margin: float = 0.15) -> None:
        w, h = scene["arena"]["size"]
        self.scale = px_per_m
        self.half = (w / 2 + margin, h / 2 + margin)
        self.size = (int(2 * self.half[0] * px_per_m) // 2 * 2, int(2 * self.half[1] * px_per_m) // 2 * 2)

    def px(self, x: float, y: float) -> tuple[int, int]:
        return int(round((x + self.half[0]) * self.scale)), int(round((self.half[1] - y) * self.scale))

    def pts(self, pts: list[Any]) -> np.ndarray:
        return np.array([self.px(float(p[0]), float(p[1])) for p in pts], dtype=np.int32)


def background(scene: dict[str, Any], fr: Frame) -> np.ndarray:
    img = np.full((fr.size[1], fr.size[0], 3), 245, np.uint8)
    w, h = scene["arena"]["size"]
    cv2.rectangle(img, fr.px(-w / 2, h / 2), fr.px(w / 2, -h / 2), (40, 40, 40), 2)
    for poly in scene["arena"]["obstacles"]:
        cv2.fillPoly(img, [fr.pts(poly)], (110, 110, 110))
    for g in scene["goals"]:
        c = fr.px(*g["position"])
        cv2.circle(img, c, max(2, int(g["radius"] * fr.scale)), (60, 170, 60), 2)
        cv2.putText(img, g["id"], (c[0] + 4, c[1] - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (40, 130, 40), 1)
    for m in scene["markers"]:
        s = m["size"] / 2
        x, y = m["position"]
        cv2.rectangle(img, fr.px(x - s, y + s), fr.px(x + s, y - s), (90, 90, 90), 1)
    return img


def draw(bg: np.ndarray, fr: Frame, scene: dict[str, Any], trails: dict[str, list[Any]],
         poses: dict[str, list[float]], t: float) -> np.ndarray:
    img = bg.copy()
    cars = [c["id"] for c in scene["cars"]]
    sizes = {o["id"]: o.get("size", 0.075) for o in scene["objects"]}
    for eid, tr in trails.items():
        if len(tr) > 1:
            col = CARS[cars.index(eid) % len(CARS)] if eid in cars else (200, 130, 220)
            cv2.polylines(img, [fr.pts(tr)], False, col, 1, cv2.LINE_AA)
    for eid, (x, y, th) in poses.items():
        if eid in cars:
            col = CARS[cars.index(eid) % len(CARS)]
            c, s = math.cos(th), math.sin(th)
            box = [(x + c * dx - s * dy, y + s * dx + c * dy) for dx, dy in ((.15, .1), (-.15, .1), (-.15, -.1), (.15, -.1))]
            cv2.fillPoly(img, [fr.pts(box)], col)
            cv2.line(img, fr.px(x, y), fr.px(x + 0.15 * c, y + 0.15 * s), (255, 255, 255), 2)
        else:
            r = max(2, int(sizes.get(eid, 0.075) * fr.scale))
            cv2.circle(img, fr.px(x, y), r, (60, 60, 220), -1, cv2.LINE_AA)
        p = fr.px(x, y)
        cv2.putText(img, eid, (p[0] + 12, p[1] - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (30, 30, 30), 1)
    cv2.putText(img, f"{scene['name']}  t = {t:7.2f} s", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1)
    return img


def write_video(scene: dict[str, Any], doc: dict[str, Any], path: str | Path, fps: float = 10.0,
                px_per_m: float = 150.0) -> int:
    """One video frame per 1/fps s of run time (the newest pose record at that time); returns frames."""
    frames = doc["frames"]
    if not frames:
        raise BadInput(f"{doc.get('folder', 'the run')} has no pose records, so there is nothing to draw")
    path = Path(path)
    if not path.parent.is_dir():
        raise BadInput(f"--export {path}: folder {path.parent} does not exist; create it or choose another path")
    fr = Frame(scene, px_per_m)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, fr.size)
    if not writer.isOpened():
        raise BadInput(f"cannot write video {path} (OpenCV mp4v); check the folder is writable")
    bg = background(scene, fr)
    trails: dict[str, list[Any]] = {}
    n, i, t = 0, 0, frames[0]["t"]
    try:
        while t <= frames[-1]["t"] + 1e-9:
            while i + 1 < len(frames) and frames[i + 1]["t"] <= t:
                i += 1
                for eid, p in frames[i]["poses"].items():
                    trails.setdefault(eid, []).append(p[:2])
            writer.write(draw(bg, fr, scene, trails, frames[i]["poses"], t))
            n += 1
            t += 1.0 / fps
    finally:
        writer.release()
    return n

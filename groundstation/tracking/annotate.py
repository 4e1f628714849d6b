"""Draw a TrackState over its frame (tag outlines, entity poses and headings, status) for review."""

from __future__ import annotations

import math

import cv2
import numpy as np

from groundstation.tracking.geometry import entity_tag_pose, tag_corners_world
from groundstation.tracking.tracker import Tracker, TrackState

GREEN, ORANGE, RED, CYAN = (60, 200, 60), (0, 160, 255), (40, 40, 230), (230, 200, 40)


def annotate(frame: np.ndarray, state: TrackState, tracker: Tracker) -> np.ndarray:
    """BGR copy of `frame` with each entity's tag square, heading arrow and id/status drawn on it."""
    img = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR) if frame.ndim == 2 else frame.copy()
    model = tracker.frame_model(img.shape[1], img.shape[0])
    scale = max(1, round(img.shape[1] / 1280))
    for m in tracker.markers.values():
        pts = model.project(tag_corners_world(m.position, m.yaw, m.size, 0.0), tracker.rvec, tracker.tvec)
        colour = CYAN if m.id in tracker.markers_used else RED
        cv2.polylines(img, [np.round(pts).astype(np.int32)], True, colour, scale, cv2.LINE_AA)
    for ent in tracker.entities.values():
        es = state.entities[ent.id]
        if es.pose is None:
            continue
        colour = GREEN if es.visible else (ORANGE if not es.lost else RED)
        c, yaw = entity_tag_pose(es.pose, ent.tag)
        h = ent.tag.height
        sq = model.project(tag_corners_world(c, yaw, ent.tag.size, h), tracker.rvec, tracker.tvec)
        cv2.polylines(img, [np.round(sq).astype(np.int32)], True, colour, scale, cv2.LINE_AA)
        x, y, th = es.pose
        ends = model.project(np.array([[x, y, h], [x + 0.15 * math.cos(th), y + 0.15 * math.sin(th), h]]),
                             tracker.rvec, tracker.tvec)
        p0, p1 = (tuple(int(v) for v in np.round(e)) for e in ends)
        cv2.arrowedLine(img, p0, p1, colour, scale, cv2.LINE_AA, tipLength=0.25)
        label = ent.id + (" stopped" if es.stopped else "") + (" lost" if es.lost else "")
        cv2.putText(img, label, (p0[0] + 8 * scale, p0[1] - 8 * scale), cv2.FONT_HERSHEY_SIMPLEX, 0.45 * scale,
                    colour, scale, cv2.LINE_AA)
    status = f"frame {state.frame}  t={state.t:.3f}s  {'full' if state.full_frame else 'roi'}  {state.detect_ms:.1f} ms"
    if not state.camera_from_markers:
        status += "  camera pose: nominal (no floor markers solved)"
    cv2.putText(img, status, (10, 24 * scale), cv2.FONT_HERSHEY_SIMPLEX, 0.6 * scale, (255, 255, 255), scale + 1,
                cv2.LINE_AA)
    return img


class AnnotationWriter:
    """Annotated output: a video when OUT ends in .mp4/.avi, one PNG when it ends in .png (the last
    frame), else a folder of PNGs."""

    def __init__(self, out: str, fps: float = 30.0):
        from pathlib import Path

        self.path = Path(out)
        self.fps = fps
        self._video: cv2.VideoWriter | None = None
        self.kind = ("video" if self.path.suffix.lower() in (".mp4", ".avi")
                     else "png" if self.path.suffix.lower() == ".png" else "folder")
        if self.kind == "folder":
            self.path.mkdir(parents=True, exist_ok=True)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._k = 0

    def write(self, img: np.ndarray) -> None:
        if self.kind == "folder":
            cv2.imwrite(str(self.path / f"track_{self._k:06d}.png"), img)
        elif self.kind == "png":
            cv2.imwrite(str(self.path), img)
        else:
            if self._video is None:
                fourcc = cv2.VideoWriter_fourcc(*("mp4v" if self.path.suffix.lower() == ".mp4" else "MJPG"))
                self._video = cv2.VideoWriter(str(self.path), fourcc, self.fps, (img.shape[1], img.shape[0]))
                if not self._video.isOpened():
                    raise OSError(f"cannot write video {self.path}; use a .png or a folder instead")
            self._video.write(img)
        self._k += 1

    def close(self) -> None:
        if self._video is not None:
            self._video.release()

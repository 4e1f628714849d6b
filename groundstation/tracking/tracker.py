"""The overhead tracker: frame + timestamp in, filtered arena poses of every tagged entity out.

Pipeline per frame: detect tags (full frame, or only in windows around each entity's predicted
position with periodic full-frame passes) -> refine corners -> camera pose from the fixed floor
markers (solvePnP over all their corners, averaged over frames while the camera holds still) ->
each entity's tag corners intersected with the plane at the tag's height -> rigid square fit ->
entity pose (CONTRACTS.md "Tag frames") -> per-entity Kalman filter.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from groundstation.errors import BadInput
from groundstation.geometry import Pose
from groundstation.scenario import Marker, Scenario, Tag
from groundstation.tracking.camera_model import CameraModel, model_for, scaled
from groundstation.tracking.detect import Detection, TagDetector, make_detector
from groundstation.tracking.filter import FilterConfig, PoseFilter
from groundstation.tracking.geometry import (
    entity_pose_from_tag,
    entity_tag_pose,
    fit_square,
    look_down_pose,
    rays_to_plane,
    solve_camera_pose,
    tag_corners_world,
)
from groundstation.tracking.refine import refine_many

DEFAULT_BACKEND = "aruco"
TAG36H11_IDS = 587
SMALL_TAG_PX = 18.0   # below this expected tag side, aruco detects on a 2x enlarged image
DECIMATE_TAG_PX = 20.0  # from this expected side up, apriltag full frames use quad_decimate 1.5


@dataclass(frozen=True)
class EntityState:
    id: str
    kind: str                               # "robot" | "object"
    tag_id: int
    pose: Pose | None                       # filtered (None until first seen)
    velocity: tuple[float, float, float]    # vx, vy (m/s), omega (rad/s)
    measured: Pose | None                   # this frame's raw tag pose, None when not detected
    visible: bool                           # detected in this frame
    stopped: bool                           # slower than the stop thresholds for the dwell time
    lost: bool                              # unseen for longer than the coast time (or never seen)
    last_seen: float | None


@dataclass(frozen=True)
class TrackState:
    frame: int
    t: float
    entities: dict[str, EntityState] = field(repr=False)
    full_frame: bool = True                 # this frame was a full-frame detection pass
    camera_from_markers: bool = False       # camera pose solved from floor markers (else nominal)
    camera_rms_px: float | None = None      # reprojection error of that solve
    markers_seen: tuple[int, ...] = ()
    unknown_tags: tuple[int, ...] = ()      # detected ids that are neither markers nor entity tags
    detect_ms: float = 0.0

    def poses(self) -> dict[str, Pose]:
        """Filtered pose of every entity currently tracked (not lost)."""
        return {k: e.pose for k, e in self.entities.items() if e.pose is not None and not e.lost}

    def to_json(self) -> dict:
        """The CONTRACTS.md `tailbot track` line."""
        return {"frame": self.frame, "t": round(self.t, 6),
                "entities": {k: [round(v, 5) for v in p] for k, p in self.poses().items()}}


@dataclass
class _Entity:
    id: str
    kind: str
    tag: Tag
    filt: PoseFilter


class Tracker:
    """Tracks the scenario's robots and objects by their tags.

    `camera_model`: intrinsics (default: the scenario's calibration file, else the default model);
    `backend`: "aruco" (default) or "apriltag"; `roi`: track in windows around predictions, with a
    full-frame pass every `full_every` frames, and every `search_every` frames while an entity is
    missing; a tracked tag that leaves its window triggers a full search in the same frame (at most
    once per `search_every` frames, so an occluded tag cannot make every frame a full pass).
    """

    def __init__(self, scenario: Scenario, camera_model: CameraModel | None = None, backend: str = DEFAULT_BACKEND,
                 *, roi: bool = True, full_every: int = 15, search_every: int = 5, refine: bool = True,
                 filter_config: FilterConfig | None = None, detector: TagDetector | None = None,
                 marker_window: int = 30):
        self.scenario = scenario
        self.model = camera_model if camera_model is not None else model_for(scenario)
        self.rvec, self.tvec = look_down_pose(scenario.camera)
        self._auto = backend if detector is None else None
        self.detector = detector if detector is not None else make_detector(backend)
        self._set_upscale(self.model)
        self.roi, self.full_every, self.search_every = roi, max(1, full_every), max(1, search_every)
        self.refine = refine
        self._ids: dict[int, str] = {}
        self.markers: dict[int, Marker] = {}
        self.entities: dict[int, _Entity] = {}
        for m in scenario.markers:
            self._claim(m.id, f"marker {m.id}")
            self.markers[m.id] = m
        for kind, items in (("robot", scenario.robots), ("object", scenario.objects)):
            for it in items:
                if it.tag is not None:
                    self._claim(it.tag.id, f"{kind} {it.id}")
                    self.entities[it.tag.id] = _Entity(it.id, kind, it.tag, PoseFilter(filter_config or FilterConfig()))
        self.camera_from_markers = False
        self.camera_rms: float | None = None
        self._marker_obs: dict[int, tuple[np.ndarray, int]] = {}
        self.marker_window = marker_window
        self._frame = -1
        self._since_full = 10**9
        self._last_rescue = -(10**9)      # frame of the last same-frame full search after a window miss
        self._last_t: float | None = None
        self._models: dict[tuple[int, int], CameraModel] = {(self.model.width, self.model.height): self.model}
        self._current = self.model

    @property
    def markers_used(self) -> tuple[int, ...]:
        """Floor markers whose averaged corners feed the camera pose."""
        return tuple(sorted(self._marker_obs))

    def expected_side_px(self, model: CameraModel) -> float:
        """Smallest tag side in pixels seen straight below the nominal camera (picks detector options)."""
        sc = self.scenario
        sizes = [(m.size, 0.0) for m in sc.markers]
        sizes += [(e.tag.size, e.tag.height) for e in list(sc.robots) + list(sc.objects) if e.tag]
        if not sizes:
            return float("inf")
        h = sc.camera.height
        return min(model.fx * s / max(h - z, 1e-3) for s, z in sizes)

    def _set_upscale(self, model: CameraModel) -> None:
        """Detector options from the expected tag size in pixels (measured in bench/tracking.py)."""
        side = self.expected_side_px(model)
        if self._auto == "aruco":
            self.detector.upscale = 2.0 if side < SMALL_TAG_PX else 1.0
        elif self._auto == "apriltag":
            self.detector.full_decimate = 1.5 if side >= DECIMATE_TAG_PX else None

    def _claim(self, tag_id: int, who: str) -> None:
        if not 0 <= tag_id < TAG36H11_IDS:
            raise BadInput(f"{who}: tag id {tag_id} is not an AprilTag 36h11 id (0..{TAG36H11_IDS - 1}); fix the scenario")
        if tag_id in self._ids:
            raise BadInput(f"tag id {tag_id} is used by both {self._ids[tag_id]} and {who}; give each a unique id")
        self._ids[tag_id] = who

    # ------------------------------------------------------------------ main entry
    def update(self, frame: np.ndarray, t: float) -> TrackState:
        """Process one frame taken at time t (seconds, non-decreasing)."""
        if frame is None or not isinstance(frame, np.ndarray) or frame.ndim not in (2, 3):
            raise BadInput("frame must be a grey or BGR image array")
        if self._last_t is not None and t < self._last_t:
            raise BadInput(f"frame time {t} is earlier than the previous frame's {self._last_t}; timestamps must "
                           "not go backwards")
        self._last_t = t
        gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        model = self.frame_model(gray.shape[1], gray.shape[0])
        self._frame += 1
        t0 = time.perf_counter()
        full = self._want_full(t)
        if full:
            dets = self._detect_full(gray)
            # tracked entities the full pass missed get their window searched too
            dets.update(self._detect_rois(gray, model, t, skip=set(dets)))
        else:
            dets = self._detect_rois(gray, model, t)
            if self._missed(dets, t) and self._frame - self._last_rescue >= self.search_every:
                # a tracked tag left its window (a strike accelerates an object from rest to 1.5 m/s
                # between two frames): search the whole frame now rather than lose it for a while
                self._last_rescue = self._frame
                full = True
                for i, d in self._detect_full(gray).items():
                    dets.setdefault(i, d)
        if self.refine and dets:
            ids = list(dets)
            refined = refine_many(gray, np.stack([dets[i].corners for i in ids]))
            dets = {i: Detection(i, r) for i, r in zip(ids, refined, strict=True)}
        self._since_full = 0 if full else self._since_full + 1
        seen_markers = tuple(sorted(i for i in dets if i in self.markers))
        if full and seen_markers:
            self._update_camera(model, {i: dets[i] for i in seen_markers})
        measured: dict[int, Pose] = {}
        for tag_id, ent in self.entities.items():
            d = dets.get(tag_id)
            if d is not None:
                z = self._measure(model, ent.tag, d.corners)
                if z is not None:
                    measured[tag_id] = z
                    ent.filt.update(z, t)
                    continue
            ent.filt.predict(t)
        detect_ms = (time.perf_counter() - t0) * 1000
        states = {}
        for tag_id, ent in self.entities.items():
            f = ent.filt
            states[ent.id] = EntityState(
                id=ent.id, kind=ent.kind, tag_id=tag_id,
                pose=f.pose() if f.initialised else None,
                velocity=f.velocity() if f.initialised else (0.0, 0.0, 0.0),
                measured=measured.get(tag_id), visible=tag_id in measured,
                stopped=f.stopped(t), lost=f.lost(t), last_seen=f.last_seen,
            )
        unknown = tuple(sorted(i for i in dets if i not in self.markers and i not in self.entities))
        return TrackState(self._frame, float(t), states, full, self.camera_from_markers, self.camera_rms,
                          seen_markers, unknown, detect_ms)

    # ------------------------------------------------------------------ steps
    def frame_model(self, w: int, h: int) -> CameraModel:
        """The camera model for w x h frames (scaled from the calibration once per size; annotate draws with it)."""
        m = self._models.get((w, h))
        if m is None:
            m = scaled(self.model, w, h)
            self._models[(w, h)] = m
        if m is not self._current:
            self._current = m
            self._set_upscale(m)
        return m

    def _want_full(self, t: float) -> bool:
        if not self.roi or self._since_full >= self.full_every:
            return True
        missing = any(e.filt.lost(t) for e in self.entities.values())
        return missing and self._since_full + 1 >= self.search_every

    def _missed(self, dets: dict[int, Detection], t: float) -> bool:
        """A tracked (initialised, not yet lost) entity whose tag the window search did not find."""
        return any(e.filt.initialised and not e.filt.lost(t) and i not in dets for i, e in self.entities.items())

    def _detect_full(self, gray: np.ndarray) -> dict[int, Detection]:
        return _by_id(self.detector.detect(gray))

    def _detect_rois(self, gray: np.ndarray, model: CameraModel, t: float,
                     skip: set[int] | None = None) -> dict[int, Detection]:
        h, w = gray.shape
        boxes = []
        for tag_id, ent in self.entities.items():
            f = ent.filt
            if not f.initialised or f.lost(t) or (skip and tag_id in skip):
                continue
            x = f.predict(t)
            c, yaw = entity_tag_pose((x[0], x[1], x[2]), ent.tag)
            pts = model.project(tag_corners_world(c, yaw, ent.tag.size * 1.25, ent.tag.height), self.rvec, self.tvec)
            side = float(np.ptp(pts[:, 0]) + np.ptp(pts[:, 1])) / 2
            depth = max(1e-3, float(np.linalg.norm(self._cam_centre() - np.array([c[0], c[1], ent.tag.height]))))
            sig_px = 3.0 * math.sqrt(max(f.P[0, 0], f.P[1, 1])) * model.fx / depth
            m = 0.5 * side + sig_px + 4
            x0, y0 = int(pts[:, 0].min() - m), int(pts[:, 1].min() - m)
            x1, y1 = int(pts[:, 0].max() + m) + 1, int(pts[:, 1].max() + m) + 1
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
            if x1 - x0 >= 8 and y1 - y0 >= 8:
                boxes.append([x0, y0, x1, y1])
        out: dict[int, Detection] = {}
        if not boxes:
            return out
        for x0, y0, x1, y1 in _merge(boxes):
            for d in self.detector.detect(gray[y0:y1, x0:x1], offset=(x0, y0)):
                out.setdefault(d.id, d)
        return out

    def _cam_centre(self) -> np.ndarray:
        R = cv2.Rodrigues(self.rvec)[0]
        return -R.T @ self.tvec

    def _update_camera(self, model: CameraModel, seen: dict[int, Detection]) -> None:
        """Average each marker's corners while they hold still (reset on a jump), then solvePnP."""
        for i, d in seen.items():
            prev = self._marker_obs.get(i)
            if prev is None or float(np.max(np.linalg.norm(prev[0] - d.corners, axis=1))) > 1.5:
                self._marker_obs[i] = (d.corners.copy(), 1)
            else:
                mean, n = prev
                n = min(n + 1, self.marker_window)
                self._marker_obs[i] = (mean + (d.corners - mean) / n, n)
        if len(self._marker_obs) < 2:       # one small tag cannot fix 6 DOF well: keep the current pose
            return
        world, image = [], []
        for i, (corners, _) in self._marker_obs.items():
            m = self.markers[i]
            world.append(tag_corners_world(m.position, m.yaw, m.size, 0.0))
            image.append(corners)
        guess = (self.rvec, self.tvec)
        try:
            rvec, tvec, rms = solve_camera_pose(model, np.vstack(world), np.vstack(image), guess)
        except (ValueError, cv2.error):
            return
        self.rvec, self.tvec, self.camera_rms = rvec, tvec, rms
        self.camera_from_markers = True

    def _measure(self, model: CameraModel, tag: Tag, corners: np.ndarray) -> Pose | None:
        xy = rays_to_plane(model, self.rvec, self.tvec, corners, tag.height)
        if not np.all(np.isfinite(xy)):
            return None
        c, yaw, res = fit_square(xy, tag.size)
        if res > 0.2 * tag.size:            # not the stated size/height: a misconfigured or foreign tag
            return None
        return entity_pose_from_tag(c, yaw, tag)


def _by_id(dets: list[Detection]) -> dict[int, Detection]:
    out: dict[int, Detection] = {}
    for d in dets:
        out.setdefault(d.id, d)
    return out


def _merge(boxes: list[list[int]]) -> list[list[int]]:
    """Union overlapping windows so no tag is cut by a window edge and none is searched twice."""
    boxes = [b[:] for b in boxes]
    merged = True
    while merged:
        merged = False
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                if a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]:
                    boxes[i] = [min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3])]
                    del boxes[j]
                    merged = True
                    break
            if merged:
                break
    return boxes

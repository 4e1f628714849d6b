"""Pinhole + distortion camera model: intrinsics from a calibration YAML or defaults from the scenario.

The calibration file is OpenCV FileStorage YAML (CONTRACTS.md: image_width, image_height,
camera_matrix, distortion_coefficients). Without one, a distortion-free model is derived from the
scenario's camera height and resolution with a field of view that covers the arena plus a margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from groundstation.errors import BadInput
from groundstation.scenario import Scenario

# Fraction of extra arena width/height kept visible around the arena by the default field of view.
DEFAULT_MARGIN = 0.06


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Intrinsics of one camera at one resolution (pixels, OpenCV conventions: pixel centres at integers)."""

    width: int
    height: int
    K: np.ndarray = field(repr=False)
    dist: np.ndarray = field(repr=False)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    def undistort_normalized(self, pts: np.ndarray) -> np.ndarray:
        """Pixel points (N, 2) -> undistorted normalized image coordinates (N, 2)."""
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 1, 2)
        if not np.any(self.dist):
            out = (p.reshape(-1, 2) - self.K[:2, 2]) / np.array([self.fx, self.fy])
            return out
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-10)
        return cv2.undistortPoints(p, self.K, self.dist, None, None, None, crit).reshape(-1, 2)

    def project(self, pts_world: np.ndarray, rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
        """World points (N, 3) -> distorted pixel points (N, 2)."""
        p = np.asarray(pts_world, dtype=np.float64).reshape(-1, 1, 3)
        img, _ = cv2.projectPoints(p, rvec, tvec, self.K, self.dist)
        return img.reshape(-1, 2)


def make_model(width: int, height: int, fx: float, fy: float | None = None,
               cx: float | None = None, cy: float | None = None, dist=None) -> CameraModel:
    fy = fx if fy is None else fy
    cx = (width - 1) / 2 if cx is None else cx
    cy = (height - 1) / 2 if cy is None else cy
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    d = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64).ravel()
    if d.size not in (4, 5, 8, 12, 14):
        raise BadInput(f"distortion coefficients must have 4, 5, 8, 12 or 14 values, got {d.size}")
    return CameraModel(int(width), int(height), K, d)


def default_model(scenario: Scenario, margin: float = DEFAULT_MARGIN) -> CameraModel:
    """A distortion-free model whose field of view covers the arena (plus margin) from the camera height.

    The camera is assumed above `camera.position` looking straight down; the focal length is the
    largest that keeps every arena corner (lying on the floor) inside the image.
    """
    w, h = scenario.camera.resolution
    cam_h = scenario.camera.height
    px, py = scenario.camera.position
    aw, ah = scenario.arena.size
    half_x = max(abs(aw / 2 - px), abs(-aw / 2 - px)) * (1 + margin)
    half_y = max(abs(ah / 2 - py), abs(-ah / 2 - py)) * (1 + margin)
    f = min((w / 2) / (half_x / cam_h), (h / 2) / (half_y / cam_h))
    return make_model(w, h, f)


def load_calibration(path: str | Path) -> CameraModel:
    """Read an OpenCV FileStorage calibration file (YAML or XML)."""
    p = Path(path)
    if not p.is_file():
        raise BadInput(f"camera calibration {p} not found; run `tailbot calibrate camera` or fix camera.calibration")
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise BadInput(f"{p}: not an OpenCV FileStorage file (YAML/XML); write it with `tailbot calibrate camera`")
        missing = [k for k in ("image_width", "image_height", "camera_matrix", "distortion_coefficients")
                   if fs.getNode(k).empty()]
        if missing:
            raise BadInput(f"{p}: missing {', '.join(missing)}; see docs/camera-yaml.md")
        width = int(fs.getNode("image_width").real())
        height = int(fs.getNode("image_height").real())
        K = fs.getNode("camera_matrix").mat()
        dist = fs.getNode("distortion_coefficients").mat()
    finally:
        fs.release()
    if K is None or K.shape != (3, 3):
        raise BadInput(f"{p}: camera_matrix must be a 3x3 matrix")
    if dist is None or dist.size not in (4, 5, 8, 12, 14):
        raise BadInput(f"{p}: distortion_coefficients must be a 1x5 or 1x8 matrix")
    if width <= 0 or height <= 0 or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise BadInput(f"{p}: image size and focal lengths must be positive")
    return CameraModel(width, height, np.asarray(K, dtype=np.float64), np.asarray(dist, np.float64).ravel())


def write_calibration(path: str | Path, model: CameraModel, rms: float | None = None) -> Path:
    """Write `model` in the CONTRACTS.md format (readable by OpenCV's own tools)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", int(model.width))
    fs.write("image_height", int(model.height))
    fs.write("camera_matrix", np.asarray(model.K, dtype=np.float64))
    fs.write("distortion_coefficients", np.asarray(model.dist, dtype=np.float64).reshape(1, -1))
    if rms is not None:
        fs.write("avg_reprojection_error", float(rms))
    fs.release()
    return p


def scaled(model: CameraModel, width: int, height: int) -> CameraModel:
    """The same lens at another resolution with the same aspect ratio (e.g. a calibration at 4K, run at 1080p)."""
    sx, sy = width / model.width, height / model.height
    if not math.isclose(sx, sy, rel_tol=0.01):
        raise BadInput(f"calibration is {model.width}x{model.height}, frames are {width}x{height}: aspect ratio "
                       "differs; recalibrate at this resolution")
    K = model.K.copy()
    K[0, :] *= sx
    K[1, :] *= sy
    K[0, 2] = (model.K[0, 2] + 0.5) * sx - 0.5
    K[1, 2] = (model.K[1, 2] + 0.5) * sy - 0.5
    return CameraModel(width, height, K, model.dist.copy())


def model_for(scenario: Scenario) -> CameraModel:
    """The scenario's calibration file when it names one, else the default model."""
    if scenario.camera.calibration is not None:
        return load_calibration(scenario.camera.calibration)
    return default_model(scenario)

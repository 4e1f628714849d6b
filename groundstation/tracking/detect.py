"""AprilTag 36h11 detection behind one interface, with two backends registered by name.

Every backend returns corners in OpenCV's convention (cv2.aruco order: 0 top-left, 1 top-right,
2 bottom-right, 3 bottom-left of the printed tag; pixel centres at integer coordinates), so the
geometry does not care which detector ran. pyapriltags (the AprilTag 3 C library) reports corners
counter-clockwise from the tag's bottom-left and in a pixel frame shifted by half a pixel; both
offsets were measured on rendered tags with known corners (tests/tracking/test_detect.py) and are
converted here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import cv2
import numpy as np

from groundstation.errors import BadInput


@dataclass(frozen=True, eq=False)
class Detection:
    id: int
    corners: np.ndarray = field(repr=False)  # (4, 2) float64, OpenCV corner order, full-frame pixels

    @property
    def centre(self) -> np.ndarray:
        return self.corners.mean(axis=0)

    @property
    def side_px(self) -> float:
        return float(np.mean(np.linalg.norm(np.roll(self.corners, -1, axis=0) - self.corners, axis=1)))


ROI_MAX_PX = 256  # images up to this size are ROI windows: cheaper aruco threshold passes


class TagDetector(Protocol):
    name: str

    def detect(self, gray: np.ndarray, offset: tuple[int, int] = (0, 0)) -> list[Detection]:
        """Tags in a uint8 grey image; `offset` (x, y) of the image in the full frame is added to corners."""
        ...


def _gray(img: np.ndarray) -> np.ndarray:
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype != np.uint8:
        raise BadInput(f"frames must be 8-bit images, got {img.dtype}")
    return img


class ArucoBackend:
    """cv2.aruco.ArucoDetector with DICT_APRILTAG_36h11.

    Its own corner refinement is off by default: the tracker's edge fit (refine.py) is more
    accurate on small tags than any of CORNER_REFINE_SUBPIX/CONTOUR/APRILTAG (measured; APRILTAG
    refinement also costs ~300 ms per 1080p frame).
    """

    name = "aruco"

    def __init__(self, refinement: str = "none", upscale: float = 1.0):
        """`upscale` > 1 detects on an enlarged copy: tags under ~18 px are found far more often
        (1280x720, 14 px tags: ~88 % -> ~98 %) at roughly upscale^2 the cost."""
        d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
        p = cv2.aruco.DetectorParameters()
        p.cornerRefinementMethod = {
            "none": cv2.aruco.CORNER_REFINE_NONE, "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
            "contour": cv2.aruco.CORNER_REFINE_CONTOUR, "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
        }[refinement]
        p.cornerRefinementWinSize = 2
        p.cornerRefinementMinAccuracy = 0.01
        p.cornerRefinementMaxIterations = 50
        # Small tags (14-40 px): short perimeters, fine threshold windows, 10 samples per bit cell
        # read away from cell edges, and up to 80 % of the dictionary's correction capacity; these
        # lift detection at 1280x720 (14 px tags) from ~60 % to ~97 % (bench/tracking.py).
        p.minMarkerPerimeterRate = 0.01
        p.adaptiveThreshWinSizeMin = 3
        p.adaptiveThreshWinSizeMax = 23
        p.adaptiveThreshWinSizeStep = 4
        p.perspectiveRemovePixelPerCell = 10
        p.perspectiveRemoveIgnoredMarginPerCell = 0.33
        p.errorCorrectionRate = 0.8
        self.params = p
        self._det = cv2.aruco.ArucoDetector(d, p)
        # ROI windows (a few tag widths) need only the small threshold windows: 3 passes, not 6.
        q = cv2.aruco.DetectorParameters()
        for name in dir(p):
            if not name.startswith("_") and not callable(getattr(p, name)):
                try:
                    setattr(q, name, getattr(p, name))
                except (AttributeError, TypeError):
                    pass
        q.adaptiveThreshWinSizeMax = 11
        self._det_roi = cv2.aruco.ArucoDetector(d, q)
        if upscale < 1.0:
            raise BadInput(f"upscale must be >= 1, got {upscale}")
        self.upscale = float(upscale)

    def detect(self, gray: np.ndarray, offset: tuple[int, int] = (0, 0)) -> list[Detection]:
        img = _gray(gray)
        s = self.upscale
        if s > 1.0:
            img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_LINEAR)
        det = self._det_roi if max(gray.shape[:2]) <= ROI_MAX_PX else self._det
        corners, ids, _ = det.detectMarkers(img)
        if ids is None:
            return []
        off = np.asarray(offset, dtype=np.float64)
        out = []
        for c, i in zip(corners, ids.ravel(), strict=True):
            c = c.reshape(4, 2).astype(np.float64)
            if s > 1.0:
                c = (c + 0.5) / s - 0.5          # pixel centres of the enlarged image -> original
            out.append(Detection(int(i), c + off))
        return out


class AprilTagBackend:
    """pyapriltags (AprilTag 3) with family tag36h11, converted to OpenCV's corner convention."""

    name = "apriltag"
    # pyapriltags corner k is OpenCV corner ORDER[k]; its pixel frame is offset by +0.5 px.
    ORDER = (1, 0, 3, 2)
    SHIFT = -0.5

    def __init__(self, quad_decimate: float = 1.0, quad_sigma: float = 0.0, refine_edges: bool = True,
                 decode_sharpening: float = 0.25, nthreads: int = 1, full_decimate: float | None = None):
        """`full_decimate`: quad decimation for full frames (ROI windows always use `quad_decimate`);
        1.5 triples full-frame speed at 1080p and still finds ~21 px tags, but loses 14 px ones."""
        try:
            from pyapriltags import Detector
        except ImportError as exc:  # pragma: no cover - dependency of the package
            raise BadInput("backend 'apriltag' needs pyapriltags: pip install pyapriltags") from exc
        self._make = lambda dec: Detector(families="tag36h11", nthreads=nthreads, quad_decimate=dec,
                                          quad_sigma=quad_sigma, refine_edges=int(refine_edges),
                                          decode_sharpening=decode_sharpening)
        self.quad_decimate = quad_decimate
        self._det = self._make(quad_decimate)
        self._full: dict[float, object] = {quad_decimate: self._det}
        self._full_decimate: float | None = None
        self.full_decimate = full_decimate

    @property
    def full_decimate(self) -> float | None:
        return self._full_decimate

    @full_decimate.setter
    def full_decimate(self, value: float | None) -> None:
        """Set (and build the detector for) the full-frame quad decimation up front, not mid-run."""
        if value and value not in self._full:
            self._full[value] = self._make(value)
        self._full_decimate = value

    def detect(self, gray: np.ndarray, offset: tuple[int, int] = (0, 0)) -> list[Detection]:
        img = np.ascontiguousarray(_gray(gray))
        det = self._det
        if self._full_decimate and max(img.shape[:2]) > ROI_MAX_PX:
            det = self._full[self._full_decimate]
        out = []
        off = np.asarray(offset, dtype=np.float64) + self.SHIFT
        for r in det.detect(img):
            if r.hamming > 1:
                continue
            c = np.empty((4, 2))
            c[list(self.ORDER)] = np.asarray(r.corners, dtype=np.float64)
            out.append(Detection(int(r.tag_id), c + off))
        return out


BACKENDS = {"aruco": ArucoBackend, "apriltag": AprilTagBackend}


def make_detector(name: str, **options) -> TagDetector:
    try:
        cls = BACKENDS[name]
    except KeyError:
        raise BadInput(f"unknown detector backend {name!r}; choose one of: {', '.join(BACKENDS)}") from None
    return cls(**options)

"""Camera intrinsics from ChArUco (or chessboard) images -> CONTRACTS.md calibration YAML.

`tailbot calibrate camera --images DIR --out camera.yaml` finds the board in every image,
calibrates with `cv2.calibrateCamera`, reports the RMS reprojection error (and per-view errors,
dropping views far worse than the rest once), and writes the OpenCV FileStorage file the tracker
reads.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from groundstation.errors import BadInput
from groundstation.tracking.camera_model import CameraModel, write_calibration
from groundstation.tracking.sources import IMAGE_SUFFIXES, _natural

MIN_VIEWS = 4
MIN_CORNERS = 6


@dataclass(frozen=True)
class BoardSpec:
    kind: str = "charuco"                 # charuco | chessboard
    squares: tuple[int, int] = (7, 5)     # squares across, down (chessboard: inner corners = squares - 1)
    square: float = 0.040                 # m
    marker: float = 0.030                 # m (charuco only)
    dictionary: str = "DICT_5X5_100"

    def charuco(self) -> cv2.aruco.CharucoBoard:
        try:
            d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        except AttributeError:
            raise BadInput(f"unknown ArUco dictionary {self.dictionary!r}; e.g. DICT_5X5_100, DICT_APRILTAG_36h11"
                           ) from None
        return cv2.aruco.CharucoBoard(self.squares, self.square, self.marker, d)

    def validate(self) -> None:
        if self.kind not in ("charuco", "chessboard"):
            raise BadInput(f"--board must be charuco or chessboard, got {self.kind!r}")
        if min(self.squares) < 3:
            raise BadInput(f"--squares must be at least 3x3, got {self.squares[0]}x{self.squares[1]}")
        if self.square <= 0 or (self.kind == "charuco" and not 0 < self.marker < self.square):
            raise BadInput("--square-size must be > 0 and --marker-size between 0 and the square size")


@dataclass(frozen=True)
class CalibrationResult:
    model: CameraModel
    rms: float                            # px, over the views used
    per_view: tuple[float, ...]           # px, per used view
    used: tuple[str, ...]
    rejected: tuple[str, ...]             # views without enough board corners or far worse than the rest

    def to_json(self) -> dict:
        return {"rms_px": round(self.rms, 4), "fx": self.model.fx, "fy": self.model.fy,
                "cx": float(self.model.K[0, 2]), "cy": float(self.model.K[1, 2]),
                "distortion": [float(v) for v in self.model.dist], "image_size": [self.model.width, self.model.height],
                "views_used": list(self.used), "views_rejected": list(self.rejected),
                "per_view_rms_px": [round(v, 4) for v in self.per_view]}


def find_board(img: np.ndarray, spec: BoardSpec) -> tuple[np.ndarray, np.ndarray] | None:
    """(object points (N, 3), image points (N, 2)) of the board in one image, or None."""
    gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if spec.kind == "chessboard":
        pattern = (spec.squares[0] - 1, spec.squares[1] - 1)
        ok, corners = cv2.findChessboardCorners(gray, pattern, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not ok:
            return None
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3))
        gx, gy = np.meshgrid(np.arange(pattern[0]), np.arange(pattern[1]))
        obj = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)]) * spec.square
        return obj.astype(np.float64), corners.reshape(-1, 2).astype(np.float64)
    board = spec.charuco()
    ch_corners, ch_ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    if ch_ids is None or len(ch_ids) < MIN_CORNERS:
        return None
    obj, imgp = board.matchImagePoints(ch_corners, ch_ids)
    return obj.reshape(-1, 3).astype(np.float64), imgp.reshape(-1, 2).astype(np.float64)


def calibrate(images: list[np.ndarray], spec: BoardSpec, names: list[str] | None = None,
              reject_factor: float = 3.0) -> CalibrationResult:
    """Calibrate from board images (all the same size)."""
    spec.validate()
    names = names or [f"view{i}" for i in range(len(images))]
    if not images:
        raise BadInput("no calibration images given")
    size = (images[0].shape[1], images[0].shape[0])
    obj, img, used, rejected = [], [], [], []
    for im, name in zip(images, names, strict=True):
        if (im.shape[1], im.shape[0]) != size:
            raise BadInput(f"{name}: image is {im.shape[1]}x{im.shape[0]}, others are {size[0]}x{size[1]}; "
                           "calibrate one resolution at a time")
        found = find_board(im, spec)
        if found is None:
            rejected.append(name)
            continue
        obj.append(found[0].astype(np.float32))
        img.append(found[1].astype(np.float32))
        used.append(name)
    if len(obj) < MIN_VIEWS:
        raise BadInput(f"board found in only {len(obj)} of {len(images)} images (need {MIN_VIEWS}); check "
                       f"--board/--squares/--dict and take more views that show the whole board")
    rms, K, dist, per = _calib(obj, img, size)
    bad = [i for i, e in enumerate(per) if e > reject_factor * np.median(per) and e > 0.5]
    if bad and len(obj) - len(bad) >= MIN_VIEWS:
        rejected += [used[i] for i in bad]
        keep = [i for i in range(len(obj)) if i not in bad]
        obj, img, used = [obj[i] for i in keep], [img[i] for i in keep], [used[i] for i in keep]
        rms, K, dist, per = _calib(obj, img, size)
    model = CameraModel(size[0], size[1], K, dist.ravel())
    return CalibrationResult(model, rms, tuple(per), tuple(used), tuple(rejected))


def _calib(obj, img, size):
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, size, None, None)
    per = []
    for o, i, r, t in zip(obj, img, rvecs, tvecs, strict=True):
        p, _ = cv2.projectPoints(o, r, t, K, dist)
        per.append(float(np.sqrt(np.mean(np.sum((p.reshape(-1, 2) - i.reshape(-1, 2)) ** 2, axis=1)))))
    return float(rms), K, dist, per


def load_images(folder: str | Path) -> tuple[list[np.ndarray], list[str]]:
    p = Path(folder)
    if not p.is_dir():
        raise BadInput(f"--images {folder}: not a folder of calibration images")
    files = sorted((f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES), key=lambda f: _natural(f.name))
    if not files:
        raise BadInput(f"--images {folder}: no images ({', '.join(IMAGE_SUFFIXES)})")
    imgs = []
    for f in files:
        im = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        if im is None:
            raise BadInput(f"{f}: cannot read image")
        imgs.append(im)
    return imgs, [f.name for f in files]


# ---------------------------------------------------------------------------------------------- CLI


def _pair(text: str) -> tuple[int, int]:
    try:
        a, b = text.lower().split("x")
        return int(a), int(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected COLSxROWS such as 7x5, got {text!r}") from None


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("camera", help="camera intrinsics from ChArUco/chessboard images -> calibration YAML",
                       description="Calibrate the overhead camera from board images and write the OpenCV "
                                   "FileStorage YAML named by [camera] calibration in the scenario.")
    p.add_argument("--images", required=True, metavar="DIR", help="folder of board images (one resolution)")
    p.add_argument("--out", required=True, metavar="YAML", help="calibration file to write")
    p.add_argument("--board", default="charuco", choices=("charuco", "chessboard"))
    p.add_argument("--squares", type=_pair, default=(7, 5), metavar="COLSxROWS", help="board squares (7x5)")
    p.add_argument("--square-size", type=float, default=0.040, help="square side in m (0.040)")
    p.add_argument("--marker-size", type=float, default=0.030, help="ChArUco marker side in m (0.030)")
    p.add_argument("--dict", default="DICT_5X5_100", help="ChArUco marker dictionary (DICT_5X5_100)")
    p.add_argument("--json", action="store_true", help="result as one JSON document on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    spec = BoardSpec(args.board, tuple(args.squares), args.square_size, args.marker_size, args.dict)
    spec.validate()
    imgs, names = load_images(args.images)
    res = calibrate(imgs, spec, names)
    write_calibration(args.out, res.model, res.rms)
    doc = res.to_json() | {"out": str(args.out)}
    if args.json:
        print(json.dumps(doc))
    else:
        print(f"calibrated from {len(res.used)} views ({len(res.rejected)} rejected): rms {res.rms:.3f} px, "
              f"fx {res.model.fx:.1f} fy {res.model.fy:.1f} -> {args.out}")
    if res.rms > 1.0:
        print(f"tailbot calibrate camera: warning: reprojection error {res.rms:.2f} px is high; retake blurred "
              "or partly hidden views", file=sys.stderr)
    return 0

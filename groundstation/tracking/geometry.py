"""Tag and camera geometry in the arena frame (CONTRACTS.md "Tag frames").

Pure functions: tag corners in the world, the nominal overhead camera pose, the camera pose from
fixed floor markers (solvePnP), ray/plane intersection and the entity pose from its tag corners.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from groundstation.geometry import wrap
from groundstation.scenario import Camera, Tag
from groundstation.tracking.camera_model import CameraModel

# Tag-frame corners of a unit tag in OpenCV order: 0 top-left, 1 top-right, 2 bottom-right,
# 3 bottom-left; tag x runs 0 -> 1, tag y runs 3 -> 0.
UNIT_CORNERS = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, -0.5]])

# Camera-to-world rotation of an ideal overhead camera: image x along world x, image y along -y.
R_DOWN = np.diag([1.0, -1.0, -1.0])


def rot2(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def tag_corners_world(center_xy, yaw: float, size: float, z: float = 0.0) -> np.ndarray:
    """(4, 3) world corners of a tag with centre `center_xy`, world yaw and side `size` at height z."""
    xy = np.asarray(center_xy, dtype=np.float64) + (UNIT_CORNERS * size) @ rot2(yaw).T
    return np.column_stack([xy, np.full(4, z)])


def entity_tag_pose(pose, tag: Tag) -> tuple[np.ndarray, float]:
    """Where an entity at pose (x, y, theta) carries its tag: (centre xy, world yaw)."""
    x, y, th = pose
    c = np.array([x, y]) + rot2(th) @ np.asarray(tag.offset, dtype=np.float64)
    return c, th + tag.yaw


def entity_pose_from_tag(center_xy, tag_yaw: float, tag: Tag) -> tuple[float, float, float]:
    """Inverse of `entity_tag_pose`: heading = tag yaw - yaw; position = centre - R(heading) offset."""
    th = wrap(tag_yaw - tag.yaw)
    p = np.asarray(center_xy, dtype=np.float64) - rot2(th) @ np.asarray(tag.offset, dtype=np.float64)
    return float(p[0]), float(p[1]), th


def look_down_pose(camera: Camera, tilt: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(rvec, tvec) world->camera of a camera at `camera.position`, `camera.height`, looking down.

    `tilt` (roll about world x, pitch about world y, radians) models a slightly crooked mount.
    """
    rx, ry = tilt
    Rx = cv2.Rodrigues(np.array([rx, 0.0, 0.0]))[0]
    Ry = cv2.Rodrigues(np.array([0.0, ry, 0.0]))[0]
    R_cw = Ry @ Rx @ R_DOWN
    C = np.array([camera.position[0], camera.position[1], camera.height])
    R_wc = R_cw.T
    return cv2.Rodrigues(R_wc)[0].ravel(), -R_wc @ C


def camera_centre(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    R = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]
    return -R.T @ np.asarray(tvec, dtype=np.float64).ravel()


def solve_camera_pose(model: CameraModel, world_pts: np.ndarray, image_pts: np.ndarray,
                      guess: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Camera pose from floor marker corners: (rvec, tvec, rms reprojection error in px).

    Uses the iterative (Levenberg-Marquardt) solver from `guess` (the nominal overhead pose) when
    given, which is stable even for a single marker; otherwise IPPE for coplanar points.
    """
    obj = np.asarray(world_pts, dtype=np.float64).reshape(-1, 1, 3)
    img = np.asarray(image_pts, dtype=np.float64).reshape(-1, 1, 2)
    if guess is not None:
        rv, tv = (np.array(g, dtype=np.float64).reshape(3, 1) for g in guess)
        ok, rvec, tvec = cv2.solvePnP(obj, img, model.K, model.dist, rv, tv, True, cv2.SOLVEPNP_ITERATIVE)
    else:
        ok, rvec, tvec = cv2.solvePnP(obj, img, model.K, model.dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise ValueError("solvePnP failed on the floor markers")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, model.K, model.dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, model.K, model.dist)
    rms = float(np.sqrt(np.mean(np.sum((proj - img) ** 2, axis=2))))
    return rvec.ravel(), tvec.ravel(), rms


def rays_to_plane(model: CameraModel, rvec: np.ndarray, tvec: np.ndarray, pixels: np.ndarray,
                  z: float) -> np.ndarray:
    """Intersect the viewing rays of distorted pixels (N, 2) with the plane at height z -> (N, 2) xy."""
    n = model.undistort_normalized(pixels)
    R = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]
    C = -R.T @ np.asarray(tvec, dtype=np.float64).ravel()
    d = np.column_stack([n, np.ones(len(n))]) @ R  # rows: R^T @ ray
    s = (z - C[2]) / d[:, 2]
    return C[:2] + d[:, :2] * s[:, None]


def fit_square(points_xy: np.ndarray, size: float) -> tuple[np.ndarray, float, float]:
    """Least-squares rigid fit of a tag square to 4 plane points: (centre, yaw, rms residual in m)."""
    P = np.asarray(points_xy, dtype=np.float64)
    Q = UNIT_CORNERS * size
    c = P.mean(axis=0)
    A = P - c
    dot = float(np.sum(Q[:, 0] * A[:, 0] + Q[:, 1] * A[:, 1]))
    crs = float(np.sum(Q[:, 0] * A[:, 1] - Q[:, 1] * A[:, 0]))
    yaw = math.atan2(crs, dot)
    res = A - Q @ rot2(yaw).T
    return c, yaw, float(np.sqrt(np.mean(np.sum(res ** 2, axis=1))))

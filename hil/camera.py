"""HIL virtual camera: renders the overhead frame the real tracking code sees.

The floor (texture, arena outline, obstacles, fixed markers) is rendered once and cached; each
frame copies it, draws optional bodies and tails, then warps only the small tag patches (AprilTag
36h11 from `cv2.aruco.generateImageMarker`, with a one-cell white quiet zone) through the
pinhole+distortion model: the tag corners are projected with `cv2.projectPoints` and the patch is
warped with `warpPerspective` into a supersampled window that is area-averaged back down (so small
tags are anti-aliased). Optics blur and sensor noise (a pre-drawn noise bank sampled at a random
offset) finish the frame. Poses are (x, y, theta) per entity id in the arena frame.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from groundstation.errors import BadInput
from groundstation.scenario import Scenario, Tag
from groundstation.tracking.camera_model import (
    CameraModel,
    default_model,
    load_calibration,
    make_model,
    write_calibration,
)
from groundstation.tracking.geometry import entity_tag_pose, look_down_pose, rot2, tag_corners_world

DICTIONARY = cv2.aruco.DICT_APRILTAG_36h11
CELLS = 8  # 6x6 data cells + 1 black border cell each side: the black square is CELLS cells wide
QUIET = 1  # white quiet-zone cells around the black square

ROBOT_BODY = (0.26, 0.16)  # length, width (m) of the drawn car body
FLOOR_GREY, BODY_GREY, OBJECT_GREY, TAIL_GREY = 128, 70, 165, 55


class VirtualCamera:
    """Overhead camera of a scenario: `render(poses)` -> uint8 frame (grey, or BGR with color=True)."""

    def __init__(self, scenario: Scenario, seed: int = 0, model: CameraModel | None = None,
                 dist=None, tilt: tuple[float, float] = (0.0, 0.0), noise: float = 2.0, blur: float = 0.6,
                 motion_blur: float = 0.0, bodies: bool = True, color: bool = False, supersample: int = 3):
        """`dist`: distortion coefficients for the default model; `motion_blur`: exposure time in s
        (0 = off; needs velocities in `render(extras={"velocities": ...})`)."""
        self.scenario = scenario
        calib = scenario.camera.calibration
        if model is None and dist is None and calib is not None and Path(calib).is_file():
            model = load_calibration(calib)          # render through the lab camera's own lens
        if model is None:
            base = default_model(scenario)
            model = base if dist is None else make_model(base.width, base.height, base.fx, dist=dist)
        self.model = model
        self.rvec, self.tvec = look_down_pose(scenario.camera, tilt)
        self.noise, self.blur, self.exposure = float(noise), float(blur), float(motion_blur)
        self.bodies, self.color, self.ss = bodies, color, max(1, int(supersample))
        self.rng = np.random.default_rng(seed)
        self._dict = cv2.aruco.getPredefinedDictionary(DICTIONARY)
        self._patches: dict[int, np.ndarray] = {}
        self._drawn: dict[int, tuple] = {}       # tag id -> (pose key, box, pixels under, pixels drawn)
        self._tags: dict[str, Tag] = {r.id: r.tag for r in scenario.robots if r.tag is not None}
        self._tags.update({o.id: o.tag for o in scenario.objects if o.tag is not None})
        self._kinds = {r.id: "robot" for r in scenario.robots}
        self._kinds.update({o.id: o for o in scenario.objects})
        self._floor = self._render_floor()
        pad = 32
        h, w = self.model.height, self.model.width
        if self.noise > 0:
            bank = self.rng.normal(0.0, self.noise, size=(h + pad, w + pad)).astype(np.float32)
            self._noise_pos = np.clip(bank, 0, 255).astype(np.uint8)
            self._noise_neg = np.clip(-bank, 0, 255).astype(np.uint8)
        self._pad = pad

    HIL_KEYS = {"noise": float, "blur": float, "motion_blur": float, "distortion": list, "tilt": list,
                "color": bool, "bodies": bool}

    @classmethod
    def from_scenario(cls, scenario: Scenario, seed: int = 0) -> VirtualCamera:
        """Camera options from the scenario's optional `[hil.camera]` table (noise, blur, motion_blur,
        distortion = [k1, k2, p1, p2, k3], tilt = [rx, ry] rad, color, bodies)."""
        opts = scenario.hil.get("camera", {})
        if not isinstance(opts, dict):
            raise BadInput("[hil.camera] must be a table such as { noise = 2.0, blur = 0.6 }")
        kw: dict = {}
        for k, v in opts.items():
            want = cls.HIL_KEYS.get(k)
            if want is None:
                raise BadInput(f"hil.camera.{k}: unknown key; allowed: {', '.join(sorted(cls.HIL_KEYS))}")
            if want is float and (isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0):
                raise BadInput(f"hil.camera.{k}: must be a number >= 0, got {v!r}")
            if want is bool and not isinstance(v, bool):
                raise BadInput(f"hil.camera.{k}: must be true or false, got {v!r}")
            if want is list and (not isinstance(v, list) or not all(isinstance(x, (int, float)) for x in v)):
                raise BadInput(f"hil.camera.{k}: must be a list of numbers, got {v!r}")
            if k == "tilt" and len(v) != 2:
                raise BadInput(f"hil.camera.tilt: must be [roll, pitch] in radians, got {v!r}")
            kw["dist" if k == "distortion" else k] = tuple(v) if k == "tilt" else v
        return cls(scenario, seed=seed, **kw)

    # ------------------------------------------------------------------ public API
    @property
    def intrinsics(self) -> CameraModel:
        return self.model

    @property
    def extrinsics(self) -> tuple[np.ndarray, np.ndarray]:
        """True (rvec, tvec) world->camera, for tests; the tracker estimates it from the floor markers."""
        return self.rvec.copy(), self.tvec.copy()

    def write_calibration(self, path: str | Path) -> Path:
        """The camera's true intrinsics as a CONTRACTS.md calibration file."""
        return write_calibration(path, self.model)

    def project(self, pts_world: np.ndarray) -> np.ndarray:
        return self.model.project(pts_world, self.rvec, self.tvec)

    def render(self, poses: dict[str, tuple[float, float, float]], extras: dict | None = None) -> np.ndarray:
        """Frame of the scene with each entity at its pose.

        extras (all optional): "hidden": ids whose tags are not drawn (occluded); "occluders": list
        of world polygons [(x, y), ...] drawn opaque at 0.5 m height; "chains": {robot id: [(x, y),
        ...]} tails; "velocities": {id: (vx, vy, omega)} for motion blur.
        """
        extras = extras or {}
        frame = self._floor.copy()
        if self.bodies:
            self._draw_bodies(frame, poses, extras.get("chains", {}))
        hidden = set(extras.get("hidden", ()))
        vel = extras.get("velocities", {})
        for eid, pose in poses.items():
            tag = self._tags.get(eid)
            if tag is None or eid in hidden:
                continue
            c, yaw = entity_tag_pose(pose, tag)
            smear = None
            if self.exposure > 0 and eid in vel:
                vx, vy, _ = vel[eid]
                p0 = np.array([[c[0], c[1], tag.height]])
                p1 = p0 + np.array([[vx, vy, 0.0]]) * self.exposure
                smear = self.project(np.vstack([p0, p1]))
                smear = smear[1] - smear[0]
            self._draw_tag(frame, tag.id, c, yaw, tag.size, tag.height, smear=smear, blur=True)
        for poly in extras.get("occluders", ()):
            pts = np.array([[x, y, 0.5] for x, y in poly])
            cv2.fillPoly(frame, [np.round(self.project(pts) * 16).astype(np.int32)], 90, cv2.LINE_AA, 4)
        if self.noise > 0:
            dy, dx = (int(v) for v in self.rng.integers(0, self._pad, size=2))
            h, w = frame.shape
            cv2.add(frame, self._noise_pos[dy:dy + h, dx:dx + w], dst=frame)
            cv2.subtract(frame, self._noise_neg[dy:dy + h, dx:dx + w], dst=frame)
        if self.color:
            return cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
        return frame

    # ------------------------------------------------------------------ layers
    def _render_floor(self) -> np.ndarray:
        """Static layer: mottled floor, arena outline, obstacles and the fixed markers."""
        w, h = self.model.width, self.model.height
        low = self.rng.normal(0.0, 1.0, size=(h // 24 + 2, w // 24 + 2)).astype(np.float32)
        tex = cv2.resize(low, (w, h), interpolation=cv2.INTER_CUBIC)
        fine = self.rng.normal(0.0, 1.0, size=(h // 4 + 1, w // 4 + 1)).astype(np.float32)
        tex = 9.0 * tex + 4.0 * cv2.resize(fine, (w, h), interpolation=cv2.INTER_LINEAR)
        floor = np.clip(FLOOR_GREY + tex, 0, 255).astype(np.uint8)
        aw, ah = self.scenario.arena.size
        outline = _dense_polygon([(-aw / 2, -ah / 2), (aw / 2, -ah / 2), (aw / 2, ah / 2), (-aw / 2, ah / 2)])
        cv2.polylines(floor, [self._pix16(outline, 0.0)], True, 40, 3, cv2.LINE_AA, 4)
        for ob in self.scenario.arena.obstacles:
            cv2.fillPoly(floor, [self._pix16(_dense_polygon(ob.polygon), 0.0)], 60, cv2.LINE_AA, 4)
        if self.blur > 0:
            floor = cv2.GaussianBlur(floor, (0, 0), self.blur)
        for m in self.scenario.markers:
            self._draw_tag(floor, m.id, np.array(m.position), m.yaw, m.size, 0.0, smear=None, blur=True)
        return floor

    def _pix16(self, xy: np.ndarray, z: float) -> np.ndarray:
        pts = np.column_stack([np.asarray(xy, dtype=np.float64), np.full(len(xy), z)])
        return np.round(self.project(pts) * 16).astype(np.int32)

    def _draw_bodies(self, frame: np.ndarray, poses, chains) -> None:
        for pts in chains.values():
            if len(pts) >= 2:
                cv2.polylines(frame, [self._pix16(np.asarray(pts), 0.0)], False, TAIL_GREY, 3, cv2.LINE_AA, 4)
        for eid, pose in poses.items():
            kind = self._kinds.get(eid)
            if kind is None:
                continue
            tag = self._tags.get(eid)
            z = 0.9 * tag.height if tag else 0.05
            R = rot2(pose[2])
            if kind == "robot":
                L, W = ROBOT_BODY
                local = np.array([[L / 2, W / 2], [-L / 2, W / 2], [-L / 2, -W / 2], [L / 2, -W / 2]])
                grey = BODY_GREY
            else:
                local = _shape_outline(kind.shape, kind.size)
                grey = OBJECT_GREY
            xy = local @ R.T + np.array(pose[:2])
            cv2.fillPoly(frame, [self._pix16(xy, z)], grey, cv2.LINE_AA, 4)

    def _patch(self, tag_id: int, cell: int) -> np.ndarray:
        """Tag image with its quiet zone; `cell` px per bit cell (cached per id)."""
        key = tag_id * 1000 + cell
        p = self._patches.get(key)
        if p is None:
            try:
                core = cv2.aruco.generateImageMarker(self._dict, tag_id, CELLS * cell, borderBits=1)
            except cv2.error as exc:
                raise BadInput(f"tag id {tag_id} is not in AprilTag 36h11 (ids 0..586); fix the scenario") from exc
            core = np.where(core > 127, 235, 22).astype(np.uint8)
            p = cv2.copyMakeBorder(core, QUIET * cell, QUIET * cell, QUIET * cell, QUIET * cell,
                                   cv2.BORDER_CONSTANT, value=235)
            self._patches[key] = p
        return p

    def _with_alpha(self, tag_id: int, cell: int, patch: np.ndarray) -> np.ndarray:
        """The patch with an opaque alpha channel (what is warped), built once per patch, not per frame."""
        key = -(tag_id * 1000 + cell) - 1
        two = self._patches.get(key)
        if two is None:
            two = self._patches[key] = np.dstack([patch, np.full_like(patch, 255)])
        return two

    def _draw_tag(self, frame: np.ndarray, tag_id: int, centre, yaw: float, size: float, z: float,
                  smear, blur: bool) -> None:
        """Warp, blend and blur one tag into `frame`. A tag drawn at the same pose over the same
        pixels as in the previous frame (an object at rest, a parked car) gets the same pixels
        back from a one-entry cache per tag instead of being warped again."""
        key = (tag_id, float(centre[0]), float(centre[1]), float(yaw), size, z, blur) if smear is None else None
        hit = self._drawn.get(tag_id) if key is not None else None
        if hit is not None and hit[0] == key:
            _, (x0, y0, x1, y1), under, out = hit
            roi = frame[y0:y1, x0:x1]
            if np.array_equal(roi, under):
                roi[:] = out
                return
        box = self._warp_tag(frame, tag_id, centre, yaw, size, z, smear, blur)
        if key is not None and box is not None:
            self._drawn[tag_id] = (key, *box)

    def _warp_tag(self, frame: np.ndarray, tag_id: int, centre, yaw: float, size: float, z: float,
                  smear, blur: bool) -> tuple[tuple[int, int, int, int], np.ndarray, np.ndarray] | None:
        """Draw the tag; returns (its box, the pixels under it before, the pixels after) or None."""
        full = size * (CELLS + 2 * QUIET) / CELLS
        outer = self.project(tag_corners_world(centre, yaw, full, z))
        inner = self.project(tag_corners_world(centre, yaw, size, z))
        side_px = float(np.max(np.linalg.norm(np.roll(inner, -1, axis=0) - inner, axis=1)))
        cell = int(min(16, max(4, math.ceil(2 * side_px / CELLS))))
        patch = self._patch(tag_id, cell)
        margin = 3 + int(math.ceil(2 * self.blur))
        if smear is not None:
            margin += int(math.ceil(np.abs(smear).max()))
        H, W = frame.shape
        x0 = max(int(math.floor(outer[:, 0].min())) - margin, 0)
        y0 = max(int(math.floor(outer[:, 1].min())) - margin, 0)
        x1 = min(int(math.ceil(outer[:, 0].max())) + margin + 1, W)
        y1 = min(int(math.ceil(outer[:, 1].max())) + margin + 1, H)
        if x1 <= x0 or y1 <= y0:
            return None
        S = self.ss
        q = QUIET * cell
        n = CELLS * cell
        src = np.array([[q, q], [q + n, q], [q + n, q + n], [q, q + n]], dtype=np.float64) - 0.5
        dst = (inner - np.array([x0, y0]) + 0.5) * S - 0.5
        Hm = cv2.getPerspectiveTransform(src.astype(np.float32), dst.astype(np.float32))
        two = self._with_alpha(tag_id, cell, patch)
        ww, hh = (x1 - x0) * S, (y1 - y0) * S
        warped = cv2.warpPerspective(two, Hm, (ww, hh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                     borderValue=(0, 0, 0, 0))
        if S > 1:
            warped = cv2.resize(warped, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
        roi = frame[y0:y1, x0:x1]
        under = roi.copy()
        a = warped[:, :, 1].astype(np.float32) * (1.0 / 255.0)
        out = roi.astype(np.float32) * (1.0 - a) + warped[:, :, 0].astype(np.float32) * a
        if smear is not None and float(np.hypot(*smear)) >= 0.5:
            out = cv2.filter2D(out, -1, _line_kernel(smear))
        if blur and self.blur > 0:
            out = cv2.GaussianBlur(out, (0, 0), self.blur)
        roi[:] = np.clip(out + 0.5, 0, 255).astype(np.uint8)
        return (x0, y0, x1, y1), under, roi.copy()


def _dense_polygon(poly, step: float = 0.05) -> np.ndarray:
    """Polygon vertices with extra points every `step` m so distortion bends straight edges."""
    pts = np.asarray(poly, dtype=np.float64)
    out = []
    for a, b in zip(pts, np.roll(pts, -1, axis=0), strict=True):
        k = max(1, int(np.linalg.norm(b - a) / step))
        out.extend(a + (b - a) * t for t in np.arange(k) / k)
    return np.array(out)


def _shape_outline(shape: str, size: float) -> np.ndarray:
    if shape == "cylinder":
        a = np.linspace(0, 2 * np.pi, 32, endpoint=False)
        return size * np.column_stack([np.cos(a), np.sin(a)])
    if shape == "star":
        a = np.linspace(0, 2 * np.pi, 10, endpoint=False) + np.pi / 2
        r = np.where(np.arange(10) % 2 == 0, size, 0.45 * size)
        return np.column_stack([r * np.cos(a), r * np.sin(a)])
    k = 4 if shape == "square" else 3
    a = np.linspace(0, 2 * np.pi, k, endpoint=False) + (np.pi / 4 if k == 4 else np.pi / 2)
    return size * np.column_stack([np.cos(a), np.sin(a)])


def _line_kernel(d: np.ndarray) -> np.ndarray:
    """Normalised box kernel along the image displacement `d` (motion blur during the exposure)."""
    L = int(math.ceil(float(np.hypot(*d)))) + 1
    k = np.zeros((2 * L + 1, 2 * L + 1), np.float32)
    for t in np.linspace(-0.5, 0.5, 4 * L + 1):
        k[int(round(L + t * d[1])), int(round(L + t * d[0]))] += 1.0
    return k / k.sum()


class FolderWriter:
    """Writes rendered frames as frame_NNNNNN.png plus `timestamps.txt` (name and t per line) that
    `groundstation.tracking.sources.ImageFolderSource` reads back."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.count = 0
        self._stamps = open(self.folder / "timestamps.txt", "w", encoding="utf-8")  # noqa: SIM115

    def write(self, frame: np.ndarray, t: float) -> Path:
        name = f"frame_{self.count:06d}.png"
        path = self.folder / name
        if not cv2.imwrite(str(path), frame):
            raise OSError(f"cannot write {path}")
        self._stamps.write(f"{name} {t:.6f}\n")
        self._stamps.flush()
        self.count += 1
        return path

    def close(self) -> None:
        self._stamps.close()

    def __enter__(self) -> FolderWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def grid_scenario(n_robots: int = 2, n_objects: int = 2, arena: tuple[float, float] = (5.0, 5.0),
                  resolution: tuple[int, int] = (1920, 1080), height: float = 3.0, tag_size: float = 0.10,
                  robot_tag_height: float = 0.12, object_tag_height: float = 0.05,
                  robot_tag_offset: tuple[float, float] = (0.0, 0.0), robot_tag_yaw: float = 0.0) -> Scenario:
    """A tracking test/bench scenario: markers near the arena corners, robots and objects on a grid."""
    from groundstation.scenario import parse_scenario

    aw, ah = arena
    mx, my = aw / 2 - 0.15, ah / 2 - 0.15
    lines = ["schema = 1", 'name = "tracking-grid"', "[arena]", f"size = [{aw}, {ah}]", "[camera]",
             f"height = {height}", f"resolution = [{resolution[0]}, {resolution[1]}]"]
    for i, (x, y) in enumerate([(-mx, -my), (mx, -my), (mx, my), (-mx, my)]):
        lines += ["[[markers]]", f"id = {i}", f"position = [{x}, {y}]", f"size = {tag_size}"]
    n = n_robots + n_objects
    cols = max(1, math.ceil(math.sqrt(n)))
    rows = math.ceil(n / cols)
    for k in range(n):
        x = -aw / 3 + (2 * aw / 3) * ((k % cols) + 0.5) / cols
        y = -ah / 3 + (2 * ah / 3) * ((k // cols) + 0.5) / rows
        if k < n_robots:
            lines += ["[[robots]]", f'id = "r{k + 1}"', f"pose = [{x:.3f}, {y:.3f}, 0.0]",
                      f"tag = {{ id = {20 + k}, size = {tag_size}, height = {robot_tag_height}, "
                      f"offset = [{robot_tag_offset[0]}, {robot_tag_offset[1]}], yaw = {robot_tag_yaw} }}"]
        else:
            j = k - n_robots
            lines += ["[[objects]]", f'id = "o{j + 1}"', f"pose = [{x:.3f}, {y:.3f}, 0.0]",
                      f"tag = {{ id = {40 + j}, size = {tag_size}, height = {object_tag_height} }}"]
    lines += ["[[goals]]", 'id = "g1"', "position = [0.0, 0.0]", "[task]", 'kind = "single"']
    if n_objects:
        lines += ['object = "o1"']
    text = "\n".join(lines) + "\n"
    if not n_objects:
        text = text.replace('kind = "single"', 'kind = "multi"\nformula = "true"')
    return parse_scenario(text)


class PlaneRenderer:
    """Renders a flat printed target (e.g. a ChArUco board image) seen by a camera at any pose,
    through the full distortion model (per-pixel inverse mapping + `cv2.remap`). Used to test
    camera calibration with known intrinsics."""

    def __init__(self, model: CameraModel):
        self.model = model
        u, v = np.meshgrid(np.arange(model.width, dtype=np.float64), np.arange(model.height, dtype=np.float64))
        pix = np.column_stack([u.ravel(), v.ravel()])
        n = model.undistort_normalized(pix)
        self._rays = np.column_stack([n, np.ones(len(n))]).T  # (3, H*W)

    def render(self, texture: np.ndarray, px_per_m: float, rvec, tvec, background: int = 90,
               noise: float = 1.5, blur: float = 0.7, rng: np.random.Generator | None = None) -> np.ndarray:
        """`texture` pixel (i, j) centre sits at target coordinates ((j + 0.5) / px_per_m, (i + 0.5) /
        px_per_m, 0); rvec/tvec map target coordinates to the camera frame."""
        R = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]
        Hm = np.column_stack([R[:, 0], R[:, 1], np.asarray(tvec, dtype=np.float64).ravel()])
        B = np.linalg.inv(Hm) @ self._rays
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = B[0] / B[2], B[1] / B[2]
        behind = B[2] <= 0
        mx = (x * px_per_m - 0.5).astype(np.float32)
        my = (y * px_per_m - 0.5).astype(np.float32)
        mx[behind] = -1e6
        shape = (self.model.height, self.model.width)
        tex = cv2.GaussianBlur(texture, (0, 0), 0.6)
        img = cv2.remap(tex, mx.reshape(shape), my.reshape(shape), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=background)
        if blur > 0:
            img = cv2.GaussianBlur(img, (0, 0), blur)
        if noise > 0:
            rng = rng or np.random.default_rng(0)
            img = np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8)
        return img

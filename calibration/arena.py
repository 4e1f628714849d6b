"""Arena survey: check the fixed floor markers against the scenario and locate any others.

`tailbot calibrate arena --source SRC --scenario S` averages marker corners over a few frames,
solves the camera pose from all configured markers, and reports per marker the reprojection error
and a leave-one-out position residual (the marker's floor position measured with the camera pose
solved from the *other* markers, minus its configured position), which exposes a marker that was
moved or mistyped. Tags that are not configured are located on the floor and printed as
`[[markers]]` lines, which is how a new arena is surveyed.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass

import cv2
import numpy as np

from groundstation.errors import BadInput
from groundstation.scenario import Scenario
from groundstation.tracking.camera_model import CameraModel
from groundstation.tracking.detect import make_detector
from groundstation.tracking.geometry import (
    camera_centre,
    fit_square,
    look_down_pose,
    rays_to_plane,
    solve_camera_pose,
    tag_corners_world,
)
from groundstation.tracking.refine import refine_many


@dataclass(frozen=True)
class MarkerCheck:
    id: int
    expected: tuple[float, float]
    measured: tuple[float, float] | None     # leave-one-out (or from the full solve with 2 markers)
    residual_m: float | None
    reproj_px: float | None
    seen: bool


@dataclass(frozen=True)
class ArenaSurvey:
    camera_position: tuple[float, float, float]
    camera_tilt_deg: float                  # angle between the optical axis and straight down
    rms_px: float
    markers: tuple[MarkerCheck, ...]
    unknown: dict[int, tuple[float, float, float, float]]   # id -> (x, y, yaw, side m) on the floor
    frames: int
    suspect: int | None = None              # the marker whose removal makes the others agree (if any)

    @property
    def worst_residual(self) -> float:
        r = [m.residual_m for m in self.markers if m.residual_m is not None]
        return max(r) if r else 0.0

    def to_json(self) -> dict:
        return {
            "camera_position": [round(v, 4) for v in self.camera_position],
            "camera_tilt_deg": round(self.camera_tilt_deg, 3), "rms_px": round(self.rms_px, 4),
            "frames": self.frames, "worst_residual_m": round(self.worst_residual, 5), "suspect": self.suspect,
            "markers": {str(m.id): {"expected": list(m.expected),
                                    "measured": None if m.measured is None else [round(v, 4) for v in m.measured],
                                    "residual_m": None if m.residual_m is None else round(m.residual_m, 5),
                                    "reproj_px": None if m.reproj_px is None else round(m.reproj_px, 3),
                                    "seen": m.seen} for m in self.markers},
            "unknown_tags": {str(k): {"position": [round(v[0], 4), round(v[1], 4)], "yaw": round(v[2], 4),
                                      "size": round(v[3], 4)} for k, v in self.unknown.items()},
        }


def survey_arena(frames: list[np.ndarray], scenario: Scenario, model: CameraModel,
                 backend: str = "aruco") -> ArenaSurvey:
    """Check the scenario's fixed markers in `frames` of a still camera."""
    if not frames:
        raise BadInput("no frames to survey")
    if len(scenario.markers) < 2:
        raise BadInput("the scenario defines fewer than 2 [[markers]]; add at least 2 (better 4, near the arena "
                       "corners) to define the arena frame")
    det = make_detector(backend)
    sums: dict[int, list[np.ndarray]] = {}
    for f in frames:
        gray = f if f.ndim == 2 else cv2.cvtColor(f, cv2.COLOR_BGR2GRAY)
        ds = det.detect(gray)
        if not ds:
            continue
        refined = refine_many(gray, np.stack([d.corners for d in ds]))
        for d, c in zip(ds, refined, strict=True):
            sums.setdefault(d.id, []).append(c)
    corners = {i: np.mean(v, axis=0) for i, v in sums.items()}
    conf = {m.id: m for m in scenario.markers}
    seen = [i for i in conf if i in corners]
    if len(seen) < 2:
        raise BadInput(f"only {len(seen)} of the scenario's markers ({', '.join(map(str, conf))}) are in view; "
                       "need at least 2: check the camera aim, lighting and marker ids")
    guess = look_down_pose(scenario.camera)

    def solve(ids):
        W = np.vstack([tag_corners_world(conf[i].position, conf[i].yaw, conf[i].size) for i in ids])
        P = np.vstack([corners[i] for i in ids])
        return solve_camera_pose(model, W, P, guess)

    rvec, tvec, rms = solve(seen)
    checks = []
    rest_rms: dict[int, float] = {}
    for i, m in conf.items():
        if i not in corners:
            checks.append(MarkerCheck(i, m.position, None, None, None, False))
            continue
        W = tag_corners_world(m.position, m.yaw, m.size)
        proj = model.project(W, rvec, tvec)
        reproj = float(np.sqrt(np.mean(np.sum((proj - corners[i]) ** 2, axis=1))))
        others = [j for j in seen if j != i]
        if len(others) >= 2:
            rv, tv, rest_rms[i] = solve(others)
        else:
            rv, tv = rvec, tvec
        c, _, _ = fit_square(rays_to_plane(model, rv, tv, corners[i], 0.0), m.size)
        res = float(np.hypot(c[0] - m.position[0], c[1] - m.position[1]))
        checks.append(MarkerCheck(i, m.position, (float(c[0]), float(c[1])), res, reproj, True))
    entity_tags = {e.tag.id for e in list(scenario.robots) + list(scenario.objects) if e.tag is not None}
    unknown = {}
    for i, c in corners.items():
        if i in conf or i in entity_tags:
            continue
        xy = rays_to_plane(model, rvec, tvec, c, 0.0)
        side = float(np.mean(np.linalg.norm(np.roll(xy, -1, axis=0) - xy, axis=1)))
        ctr, yaw, _ = fit_square(xy, side)
        unknown[i] = (float(ctr[0]), float(ctr[1]), float(yaw), side)
    suspect = None
    if len(rest_rms) >= 3 and rms > 0.5:
        best = min(rest_rms, key=rest_rms.get)
        if rest_rms[best] < 0.5 * rms:
            suspect = best
    C = camera_centre(rvec, tvec)
    R = cv2.Rodrigues(rvec)[0]
    axis = R.T @ np.array([0.0, 0.0, 1.0])
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, -axis[2]))))
    return ArenaSurvey((float(C[0]), float(C[1]), float(C[2])), tilt, rms, tuple(checks), unknown, len(frames),
                       suspect)


# ---------------------------------------------------------------------------------------------- CLI


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("arena", help="check the fixed floor markers against the scenario (per-marker residuals)",
                       description="Survey the arena: solve the camera pose from the scenario's fixed markers, "
                                   "report per-marker residuals, and locate tags the scenario does not list. "
                                   "Exit 1 when a residual exceeds --tolerance.")
    p.add_argument("--source", required=True, metavar="SRC", help="camera index, video file or image folder")
    p.add_argument("--scenario", required=True, metavar="SCENARIO")
    p.add_argument("--calibration", metavar="YAML", help="camera calibration (overrides the scenario's)")
    p.add_argument("--frames", type=int, default=10, help="frames to average (10)")
    p.add_argument("--backend", choices=("aruco", "apriltag"), default="aruco")
    p.add_argument("--tolerance", type=float, default=0.01, help="largest acceptable residual in m (0.01)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from groundstation.scenario import load_scenario
    from groundstation.tracking import load_calibration, model_for, open_source

    if args.frames < 1:
        raise BadInput(f"--frames must be >= 1, got {args.frames}")
    scenario = load_scenario(args.scenario)
    model = load_calibration(args.calibration) if args.calibration else model_for(scenario)
    src = open_source(args.source)
    frames = []
    try:
        while len(frames) < args.frames:
            f = src.read()
            if f is None:
                break
            frames.append(f.image)
    finally:
        src.close()
    s = survey_arena(frames, scenario, model, args.backend)
    ok = s.worst_residual <= args.tolerance and all(m.seen for m in s.markers)
    if args.json:
        print(json.dumps(s.to_json() | {"ok": ok, "tolerance_m": args.tolerance}))
    else:
        x, y, z = s.camera_position
        print(f"camera at ({x:+.3f}, {y:+.3f}, {z:.3f}) m, tilt {s.camera_tilt_deg:.2f} deg, marker rms "
              f"{s.rms_px:.3f} px over {s.frames} frames")
        for m in s.markers:
            if not m.seen:
                print(f"  marker {m.id}: NOT SEEN (expected at {m.expected})")
            else:
                flag = "" if m.residual_m <= args.tolerance else "  <-- exceeds tolerance"
                print(f"  marker {m.id}: residual {m.residual_m * 1000:.1f} mm, reprojection {m.reproj_px:.2f} px"
                      f"{flag}")
        if s.suspect is not None:
            print(f"  marker {s.suspect} disagrees with the others: check its position/yaw/size in the scenario")
        for i, (ux, uy, yaw, side) in s.unknown.items():
            print(f"  unlisted tag {i} on the floor plane:\n    [[markers]]\n    id = {i}\n"
                  f"    position = [{ux:.3f}, {uy:.3f}]\n    size = {side:.3f}\n    yaw = {yaw:.4f}")
    return 0 if ok else 1

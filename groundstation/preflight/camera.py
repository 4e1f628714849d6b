"""Camera and scene checks: pure functions over what the camera delivered and the tracker saw.

Why: a covered tag, a stalled stream or a calibration file from another resolution show up only
mid-run as tracking losses; measured before arming they name the camera, the marker or the entity.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from groundstation.geometry import Pose
from groundstation.preflight.checklist import Result, bad, check, ok
from groundstation.preflight.limits import Limits
from groundstation.scenario import Scenario


@dataclass(frozen=True)
class CameraObs:
    """What the preflight window saw. Frame times are arrival times (s) at the reader thread."""

    error: str | None = None                        # the camera did not open: why
    source: str = ""
    frame_times: tuple[float, ...] = ()
    window_s: float = 0.0
    frame_size: tuple[int, int] | None = None       # width, height of the frames
    calibration_size: tuple[int, int] | None = None # width, height of the tracker's camera model
    calibration_from: str = "default model"
    markers_seen: frozenset[int] = frozenset()
    fitted: bool = False                            # camera pose solved from the floor markers
    rms_px: float | None = None
    poses: Mapping[str, Pose] = field(default_factory=dict)   # last tracked pose of each entity
    ages: Mapping[str, float] = field(default_factory=dict)   # s since each entity was last tracked


def camera_checks(sc: Scenario, obs: CameraObs, lim: Limits) -> list[Result]:
    if obs.error is not None:
        return [bad("camera", "camera", obs.error, "opens", "check the cable, the device index or the stream URL "
                    "(--source)")]
    out = [check("camera", "camera", bool(obs.frame_times), f"{len(obs.frame_times)} frames in {obs.window_s:.1f} s",
                 "at least 1", f"the camera {obs.source} opened but sent no frame: check the stream")]
    fps = len(obs.frame_times) / obs.window_s if obs.window_s > 0 else 0.0
    want = lim.min_fps
    if lim.declared_fps:
        want = max(want, lim.rate_fraction * lim.declared_fps)
    out.append(check("frame_rate", "camera", fps >= want, f"{fps:.1f} Hz", f">= {want:.1f} Hz",
                     "the camera stalls or delivers too slowly: check the cable/network and the camera's frame "
                     "rate setting, and that nothing else reads it"))
    out.append(_calibration(obs))
    out += _markers(sc, obs, lim)
    return out


def _calibration(obs: CameraObs) -> Result:
    if obs.frame_size is None or obs.calibration_size is None:
        return bad("calibration", "camera", "no frame to compare", "frame size = calibration size",
                   "fix the camera first")
    fw, fh = obs.frame_size
    cw, ch = obs.calibration_size
    what = f"frames {fw}x{fh}, calibration {cw}x{ch} ({obs.calibration_from})"
    if (fw, fh) == (cw, ch):
        return ok("calibration", "camera", what)
    if math.isclose(fw / cw, fh / ch, rel_tol=0.01):
        return ok("calibration", "camera", what + ", scaled to the frames", "same aspect ratio")
    return bad("calibration", "camera", what, "same size or aspect ratio",
               f"the calibration is for another resolution: set the camera to {cw}x{ch}, or recalibrate at "
               f"{fw}x{fh} with `tailbot calibrate camera` and point the scenario's camera.calibration at it")


def _markers(sc: Scenario, obs: CameraObs, lim: Limits) -> list[Result]:
    want = [m.id for m in sc.markers]
    if not want:
        return [bad("markers", "camera", "the scenario has no floor markers", "every marker seen",
                    "add [[markers]] (tags fixed on the floor) to the scenario so the arena frame is measured"),
                bad("arena_fit", "camera", "nothing to fit", f"<= {lim.max_rms_px:g} px", "add floor markers")]
    missing = [i for i in want if i not in obs.markers_seen]
    out = [check("markers", "camera", not missing, f"{len(want) - len(missing)}/{len(want)} seen"
                 + (f", not seen: {', '.join(map(str, missing))}" if missing else ""), "all",
                 f"floor marker(s) {', '.join(map(str, missing))} not seen: uncover them (cables, people, glare) "
                 "and check the camera sees the whole arena and the scenario's marker ids")]
    if not obs.fitted or obs.rms_px is None:
        out.append(bad("arena_fit", "camera", "no fit (fewer than two markers seen)", f"<= {lim.max_rms_px:g} px",
                       "make at least two floor markers visible"))
    else:
        out.append(check("arena_fit", "camera", obs.rms_px <= lim.max_rms_px, f"{obs.rms_px:.2f} px",
                         f"<= {lim.max_rms_px:g} px",
                         "the markers do not fit the scenario's layout: check their measured positions and sizes "
                         "in the scenario (`tailbot calibrate arena`) and the camera calibration"))
    return out


def _radius(sc: Scenario, eid: str, body_radius: float) -> float:
    for o in sc.objects:
        if o.id == eid:
            return o.size
    return body_radius


def scene_checks(sc: Scenario, obs: CameraObs, lim: Limits, body_radius: float) -> list[Result]:
    """Every car and task object seen now, inside the arena, and clear of every other body."""
    ids = [r.id for r in sc.robots] + [o.id for o in sc.objects]
    out: list[Result] = []
    seen = {e: obs.poses[e] for e in ids if e in obs.poses and obs.ages.get(e, math.inf) <= lim.seen_max_age}
    for e in ids:
        age = obs.ages.get(e)
        what = "never tracked" if age is None or e not in obs.poses else f"last tracked {age:.1f} s ago"
        out.append(check("seen", e, e in seen, "tracked now" if e in seen else what,
                         f"tracked within {lim.seen_max_age:g} s",
                         f"{e}'s tag is not seen: uncover it, check it is in the camera's view and that the "
                         "scenario's tag id and size match the printed tag"))
    hw, hh = sc.arena.size[0] / 2, sc.arena.size[1] / 2
    for e, p in seen.items():
        r = _radius(sc, e, body_radius)
        past = max(abs(p[0]) + r - hw, abs(p[1]) + r - hh)
        out.append(check("in_arena", e, past <= lim.edge_tolerance, f"at ({p[0]:.2f}, {p[1]:.2f})"
                         + (f", {past:.2f} m past the edge" if past > 0 else ""),
                         f"inside {sc.arena.size[0]:g} x {sc.arena.size[1]:g} m",
                         f"move {e} inside the arena (|x| <= {hw - r:.2f}, |y| <= {hh - r:.2f} m)"))
    for e, clash in overlaps(sc, seen, lim, body_radius).items():
        out.append(check("overlap", e, not clash, "clear" if not clash else "overlaps " + ", ".join(clash),
                         "clear of every body", f"move {e} apart from {', '.join(clash)}"))
    return out


def overlaps(sc: Scenario, poses: Mapping[str, Pose], lim: Limits, body_radius: float) -> dict[str, list[str]]:
    """Entity -> the bodies (entities, obstacles) its footprint overlaps."""
    out: dict[str, list[str]] = {e: [] for e in poses}
    ids = list(poses)
    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            d = math.hypot(poses[a][0] - poses[b][0], poses[a][1] - poses[b][1])
            if d < _radius(sc, a, body_radius) + _radius(sc, b, body_radius) - lim.edge_tolerance:
                out[a].append(b)
                out[b].append(a)
        for k, ob in enumerate(sc.arena.obstacles):
            if _inside(poses[a][:2], ob.polygon):
                out[a].append(f"obstacle {k}")
    return out


def _inside(p: Sequence[float], poly: Sequence[Sequence[float]]) -> bool:
    x, y = p[0], p[1]
    inside = False
    n = len(poly)
    for i in range(n):
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside

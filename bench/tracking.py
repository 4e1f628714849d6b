"""Tracking benchmark: frames/s and detection rate with 12 tagged entities (+4 floor markers) at
1280x720 and 1920x1080, for full-frame detection with each backend and for ROI tracking, plus the
virtual camera's render time and the corner accuracy of each refinement choice. Prints medians and
ratios against full-frame aruco measured in the same run.

Run: .venv/bin/python bench/tracking.py [--frames N] [--repeat R]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

# Keep bench/ off the import path so a benchmark named like a package can never shadow it.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

import numpy as np  # noqa: E402

from groundstation.tracking import Tracker  # noqa: E402
from groundstation.tracking.detect import ArucoBackend, make_detector  # noqa: E402
from groundstation.tracking.geometry import entity_tag_pose, tag_corners_world  # noqa: E402
from groundstation.tracking.refine import refine_many  # noqa: E402
from hil.camera import VirtualCamera, grid_scenario  # noqa: E402

DIST = [-0.05, 0.01, 0.0, 0.0, 0.0]
FPS = 30.0


def sequence(scene, n: int):
    base = {r.id: r.pose for r in scene.robots} | {o.id: o.pose for o in scene.objects}
    out = []
    for k in range(n):
        t = k / FPS
        out.append({e: (p[0] + 0.25 * math.sin(0.8 * t + i), p[1] + 0.25 * math.cos(1.1 * t + i), 0.6 * t + i)
                    for i, (e, p) in enumerate(base.items())})
    return out


def run_tracker(scene, cam, frames, truths, backend: str, roi: bool):
    tr = Tracker(scene, cam.intrinsics, backend=backend, roi=roi)
    times, cpu, found, total, errs, full_ms = [], [], 0, 0, [], []
    for k, (f, truth) in enumerate(zip(frames, truths, strict=True)):
        t0, c0 = time.perf_counter(), time.process_time()
        st = tr.update(f, k / FPS)
        dt = time.perf_counter() - t0
        cpu.append(time.process_time() - c0)
        times.append(dt)
        if st.full_frame:
            full_ms.append(dt * 1000)
        for eid, p in truth.items():
            total += 1
            m = st.entities[eid].measured
            if m is not None:
                found += 1
                errs.append(math.hypot(m[0] - p[0], m[1] - p[1]))
    med = float(np.median(times))
    return {"ms": med * 1000, "fps": 1.0 / med, "cpu_ms": float(np.median(cpu)) * 1000, "rate": found / total, "err_mm": 1000 * max(errs) if errs else float("nan"),
            "full_ms": float(np.median(full_ms)) if full_ms else float("nan"), "p95_ms": float(np.percentile(times, 95)) * 1000}


def corner_accuracy(scene, cam, frames, truths):
    """RMS corner error (px) vs the rendered truth for each refinement choice."""
    rows = {}
    variants = [("aruco none", ArucoBackend("none"), False), ("aruco subpix", ArucoBackend("subpix"), False),
                ("aruco contour", ArucoBackend("contour"), False), ("aruco none + edge fit", ArucoBackend("none"), True),
                ("apriltag", make_detector("apriltag"), False), ("apriltag + edge fit", make_detector("apriltag"), True)]
    for name, det, edge in variants:
        errs = []
        for f, truth in list(zip(frames, truths, strict=True))[:3]:
            exp = {m.id: cam.project(tag_corners_world(m.position, m.yaw, m.size, 0.0)) for m in scene.markers}
            for e in list(scene.robots) + list(scene.objects):
                c, yaw = entity_tag_pose(truth[e.id], e.tag)
                exp[e.tag.id] = cam.project(tag_corners_world(c, yaw, e.tag.size, e.tag.height))
            ds = [d for d in det.detect(f) if d.id in exp]
            if not ds:
                continue
            cs = np.stack([d.corners for d in ds])
            if edge:
                cs = refine_many(f, cs)
            errs += [np.sum((c - exp[d.id]) ** 2, axis=1) for d, c in zip(ds, cs, strict=True)]
        rows[name] = float(np.sqrt(np.mean(np.concatenate(errs)))) if errs else float("nan")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=3, help="runs per mode; the fastest median is kept (a shared "
                    "machine's other jobs only ever slow a run down)")
    args = ap.parse_args()
    import os

    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (wall-clock figures scale with it; "
          "'cpu ms' is this process's CPU time per frame)")
    for res in ((1280, 720), (1920, 1080)):
        scene = grid_scenario(4, 8, arena=(5.0, 5.0), resolution=res)
        cam = VirtualCamera(scene, seed=0, dist=DIST)
        truths = sequence(scene, args.frames)
        t0 = time.perf_counter()
        rts = []
        frames = []
        for p in truths:
            t1 = time.perf_counter()
            frames.append(cam.render(p))
            rts.append(time.perf_counter() - t1)
        side = cam.intrinsics.fx * 0.10 / 2.88
        print(f"\n== {res[0]}x{res[1]}, 12 entity tags + 4 markers, 10 cm tags ~{side:.0f} px, 5 m arena from 3 m; "
              f"render median {1000 * np.median(rts):.1f} ms/frame ({time.perf_counter() - t0:.1f} s total)")
        base = None
        print(f"{'mode':<22}{'median ms':>10}{'p95 ms':>9}{'fps':>8}{'x base':>8}{'cpu ms':>8}{'detect':>9}"
              f"{'max err mm':>12}{'full-pass ms':>14}")
        for backend in ("aruco", "apriltag"):
            for roi in (False, True):
                r = min((run_tracker(scene, cam, frames, truths, backend, roi) for _ in range(max(1, args.repeat))),
                        key=lambda x: x["ms"])
                if base is None:
                    base = r["ms"]
                name = f"{backend} {'ROI' if roi else 'full-frame'}"
                print(f"{name:<22}{r['ms']:>10.1f}{r['p95_ms']:>9.1f}{r['fps']:>8.1f}{base / r['ms']:>8.2f}"
                      f"{r['cpu_ms']:>8.1f}{100 * r['rate']:>8.1f}%{r['err_mm']:>12.2f}{r['full_ms']:>14.1f}")
        print("corner rms vs truth (px):", ", ".join(f"{k} {v:.3f}" for k, v in
                                                     corner_accuracy(scene, cam, frames, truths).items()))


if __name__ == "__main__":
    main()

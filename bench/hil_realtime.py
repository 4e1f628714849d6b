"""HIL real-time factor: sim seconds per wall second for 1, 2 and 4 cars (tails included), with and
without the virtual camera, firmware under MicroPython over the simulated radio.

Prints medians of --reps runs and ratios against the physics-only world measured in the same run.
Run: .venv/bin/python bench/hil.py [--sim 5] [--python micropython|cpython]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from groundstation.scenario import Scenario, parse_scenario  # noqa: E402
from hil.orchestrator import Orchestrator  # noqa: E402
from hil.params import PhysicsParams  # noqa: E402
from hil.world import World  # noqa: E402


def bench_scenario(n_cars: int) -> Scenario:
    """n cars (0.70 m / 18-link tails) in a row, one object each, tags for the camera."""
    lines = ["schema = 1", f'name = "bench-{n_cars}"', "[arena]", "size = [5.18, 4.27]"]
    for k, (x, y) in enumerate([(-2.0, -1.6), (2.0, -1.6), (2.0, 1.6), (-2.0, 1.6)]):
        lines += ["[[markers]]", f"id = {k}", f"position = [{x}, {y}]"]
    for i in range(n_cars):
        y = -1.5 + i * 1.0
        lines += ["[[robots]]", f'id = "r{i + 1}"', f"pose = [-1.2, {y}, 0.0]",
                  f"tag = {{ id = {20 + i}, size = 0.10, height = 0.12 }}",
                  "[[objects]]", f'id = "o{i + 1}"', f"pose = [0.5, {y}, 0.0]",
                  f"tag = {{ id = {40 + i}, size = 0.10, height = 0.05 }}"]
    lines += ["[[goals]]", 'id = "g1"', "position = [1.5, 0.0]", "[task]", 'kind = "multi"',
              'formula = "forall o. AT(o, g1)"']
    return parse_scenario("\n".join(lines))


def physics_only(n_cars: int, sim: float) -> float:
    w = World.from_scenario(bench_scenario(n_cars), seed=1)
    for i in range(n_cars):
        w.set_command(f"r{i + 1}", 0.4, 0.3, 0)
    t0 = time.perf_counter()
    w.step(sim)
    return sim / (time.perf_counter() - t0)


CPU: dict[tuple[int, bool], list[float]] = {}


def _proc_cpu(pid: int) -> float:
    """utime + stime of a process from /proc (Linux), seconds; 0 when unavailable."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0


def _cpu(o: Orchestrator) -> float:
    kids = [fw.proc.pid for fw in o.firmware.values() if getattr(fw, "proc", None) is not None]
    return time.process_time() + sum(_proc_cpu(pid) for pid in kids)


def full(n_cars: int, camera: bool, sim: float, python: str) -> float:
    with Orchestrator(bench_scenario(n_cars), seed=1, python=python, camera=camera) as o:
        if camera:
            o.on_frame(lambda img, t: None)
        o.run_for(0.05)                                  # boot traffic out of the way
        c0 = _cpu(o)
        t0 = time.perf_counter()
        o.run_for(sim)
        wall = time.perf_counter() - t0
        CPU.setdefault((n_cars, camera), []).append((_cpu(o) - c0) / sim)
        return sim / wall


REPS = 3


def median(f, *args) -> float:
    return statistics.median(f(*args) for _ in range(REPS))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim", type=float, default=5.0, help="sim seconds per run (default 5)")
    ap.add_argument("--python", default="micropython", help="firmware interpreter: micropython | cpython")
    ap.add_argument("--reps", type=int, default=3, help="runs per figure (median; default 3)")
    args = ap.parse_args()
    global REPS
    REPS = max(1, args.reps)
    have_camera = importlib.util.find_spec("hil.camera") is not None
    load = os.getloadavg()[0]
    print(f"HIL real-time factor (sim s / wall s), median of {REPS} runs of {args.sim:g} sim s, "
          f"firmware under {args.python}, physics dt {PhysicsParams().dt * 1e3:g} ms, "
          f"{os.cpu_count()} cores, load average {load:.1f} at start")
    base = median(physics_only, 1, args.sim)
    print(f"baseline: physics only, 1 car: {base:8.1f}x")
    print(f"{'cars':>4} {'physics only':>13} {'full, no camera':>16} {'full + camera':>14} {'vs baseline':>12}"
          f" {'CPU s/sim s (no cam, cam)':>27}")
    for n in (1, 2, 4):
        ph = median(physics_only, n, args.sim)
        nocam = median(full, n, False, args.sim, args.python)
        cam = median(full, n, True, args.sim, args.python) if have_camera else float("nan")
        c_no = statistics.median(CPU.get((n, False), [float("nan")]))
        c_cam = statistics.median(CPU.get((n, True), [float("nan")]))
        print(f"{n:>4} {ph:12.1f}x {nocam:15.1f}x {cam:13.1f}x {cam / base:11.3f} {c_no:13.3f} {c_cam:13.3f}")
    print(f"load average {os.getloadavg()[0]:.1f} at end (figures drop when other work shares the cores)")
    print("CPU s/sim s = orchestrator process + firmware processes; on an idle machine with k cores the")
    print("real-time factor is at least 1 / that figure (everything serial) and up to k / that figure.")
    if not have_camera:
        print("(hil/camera.py not present: camera column skipped)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

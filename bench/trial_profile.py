"""Bench: where one HIL trial's time goes, per stage (the throughput work of issue 20).

    .venv/bin/python bench/trial_profile.py [--seed 1] [--no-camera] [--scenario NAME]

Runs one `tailbot sim` trial with timers wrapped around its stages and prints, per stage, the
calls, the wall time and the CPU time of the thread that ran it (thread CPU: a machine loaded by
others inflates the wall figures, hardly the CPU ones); then the run's totals: wall, CPU of this
process (all threads) and of the firmware processes. Stages nest (a ground-station cycle contains
its planning; the lockstep advance contains physics, firmware exchanges and frame deliveries), so
the column does not add up; "main thread, unaccounted" is the main thread's CPU outside them all.
The last line is the trial's ceiling: sim time over the main thread's own CPU (what no other core can
take), the real-time factor it would reach if it never waited for the camera thread or the firmware.
"""

from __future__ import annotations

import argparse
import collections
import functools
import resource
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

STATS: dict[str, list[float]] = collections.defaultdict(lambda: [0, 0.0, 0.0])
_depth = threading.local()
AHEAD = {True: 0, False: 0}      # Orchestrator.send_ahead results: ticks started before the cycle, or not


def wrap(owner: Any, name: str, label: str) -> None:
    """Time `owner.name` (a function or method) under `label`; nested calls of one label count once."""
    fn = getattr(owner, name)

    @functools.wraps(fn)
    def timed(*a: Any, **kw: Any) -> Any:
        active = getattr(_depth, "labels", None)
        if active is None:
            active = _depth.labels = set()
        if label in active:
            return fn(*a, **kw)
        active.add(label)
        w0, c0 = time.perf_counter(), time.thread_time()
        try:
            return fn(*a, **kw)
        finally:
            s = STATS[label]
            s[0] += 1
            s[1] += time.perf_counter() - w0
            s[2] += time.thread_time() - c0
            active.discard(label)

    setattr(owner, name, timed)


def instrument() -> None:
    from groundstation.executive import SingleObjectExecutive
    from groundstation.fleet.loop import Fleet
    from groundstation.planning import planner
    from groundstation.runtime import loop, result
    from groundstation.tracking.detect import ArucoBackend
    from groundstation.tracking.refine import refine_many
    from groundstation.tracking.tracker import Tracker
    from hil import firmware_runner, orchestrator, simrun
    from hil.camera import VirtualCamera
    from hil.radio import RadioLink
    from hil.world import World

    wrap(loop.Runtime, "cycle", "ground-station cycle (all)")
    wrap(orchestrator.Orchestrator, "step_until", "lockstep advance (all)")
    wrap(World, "step", "physics (world.step)")
    wrap(World, "sensors", "physics sensors")
    wrap(firmware_runner.FirmwareProcess, "tick", "firmware exchange (incl. wait)")
    wrap(RadioLink, "to_car", "radio")
    wrap(RadioLink, "to_ground", "radio")
    wrap(RadioLink, "deliver_to_car", "radio")
    wrap(RadioLink, "deliver_to_ground", "radio")
    wrap(orchestrator.Orchestrator, "_deliver", "frame delivery (wait + publish)")
    wrap(VirtualCamera, "render", "camera render")
    wrap(Tracker, "update", "tracker update")
    wrap(ArucoBackend, "detect", "tag detection (aruco)")
    wrap(Tracker, "_detect_full", "tag detection, full frames")
    tracking_refine = sys.modules["groundstation.tracking.tracker"]
    tracking_refine.refine_many = functools.wraps(refine_many)(_timed_fn(refine_many, "corner refinement"))
    wrap(SingleObjectExecutive, "update", "executive update (planning, dispatch)")
    wrap(planner.Planner, "_replan", "replanning")
    wrap(Fleet, "poll", "fleet poll (links)")
    wrap(Fleet, "feed_poses", "fleet feed_poses")
    wrap(simrun, "prepare", "plan (prepare)")
    wrap(simrun, "write_run_report", "run report (after the wall figure)")
    wrap(result, "run_result", "run result")
    send_ahead = getattr(orchestrator.Orchestrator, "send_ahead", None)
    if send_ahead is None:            # an older tree (bench run against a base revision)
        return

    def counted(self: Any) -> bool:
        ok = send_ahead(self)
        AHEAD[ok] += 1
        return ok

    orchestrator.Orchestrator.send_ahead = counted


def _timed_fn(fn: Any, label: str) -> Any:
    holder = type("H", (), {"f": staticmethod(fn)})
    wrap(holder, "f", label)
    return holder.f


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper_fig3_9")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-camera", action="store_true")
    a = ap.parse_args()
    from groundstation.scenario import load_scenario
    from hil.simrun import SimOptions, run_scenario

    instrument()
    sc = load_scenario(a.scenario)
    main_c0, c0, w0 = time.thread_time(), time.process_time(), time.perf_counter()
    k0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory(prefix="trial-profile-") as out:
        res = run_scenario(sc, SimOptions(seed=a.seed, out=f"{out}/run", camera=not a.no_camera, progress=False))
    wall, cpu, main_cpu = time.perf_counter() - w0, time.process_time() - c0, time.thread_time() - main_c0
    k1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    fw = (k1.ru_utime + k1.ru_stime) - (k0.ru_utime + k0.ru_stime)
    sim = res["sim_time_s"]
    print(f"seed {a.seed} ({'no camera' if a.no_camera else 'camera'}): {'ok' if res['success'] else 'FAILED'}, "
          f"sim {sim:.1f} s, primitives {' '.join(res.get('primitives', []))}")
    print(f"{'stage':<40} {'calls':>7} {'wall s':>8} {'cpu s':>8} {'cpu/sim s':>9}")
    for label, (n, w, c) in sorted(STATS.items(), key=lambda kv: -kv[1][2]):
        print(f"{label:<40} {int(n):7d} {w:8.2f} {c:8.2f} {c / sim:9.4f}")
    top = sum(STATS[k][2] for k in ("ground-station cycle (all)", "plan (prepare)", "run report (after the wall figure)",
                                    "run result"))
    print(f"{'main thread, unaccounted':<40} {'':>7} {'':>8} {main_cpu - top:8.2f}")
    if AHEAD[True] + AHEAD[False]:
        print(f"firmware ticks sent ahead of the ground-station cycle: {AHEAD[True]} of {AHEAD[True] + AHEAD[False]} "
              "cycles (the others had radio bytes waiting)")
    print(f"total: wall {wall:.2f} s (rtf {sim / wall:.2f}), this process cpu {cpu:.2f} s (main thread {main_cpu:.2f}), "
          f"firmware cpu {fw:.2f} s; cpu per sim s {(cpu + fw) / sim:.3f}")
    own = main_cpu - STATS["run report (after the wall figure)"][2]
    print(f"ceiling: the main thread's own CPU in the run is {own:.2f} s (it cannot move to another core: the "
          f"lockstep loop, physics, planning, the ground-station cycle), so with no waiting at all (an instant camera "
          f"and firmware) this trial's real-time factor is at most {sim / own:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

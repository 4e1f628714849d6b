"""Bench: the default `tailbot sim` scenario over many seeds (success rate, wall time, final errors).

    .venv/bin/python bench/sim.py [--seeds 10] [--jobs 1] [--no-camera] [--max-time 300] [--scenario NAME]
        [--model paper|hil|PATH] [--json FILE] [--out DIR]

Each seed is one whole HIL run (MicroPython firmware, radio, pty, physics, camera -> tracking,
planner/executive). Prints one line per seed and the summary: success rate, median/max wall time,
median sim time and real-time factor, median/max final goal error, and the CPU the run cost per
simulated second (the bench process plus its firmware child processes: unlike the wall time, a
machine loaded by others does not inflate it much). --jobs > 1 runs seeds in parallel (their wall
times then include the competition for the cores; use --jobs 1 for the per-run wall-time figure).
`--json FILE` writes every seed's record (success, final errors, primitives, sim time, figures) so
two trees' runs can be compared seed by seed (determinism). `--out DIR` keeps every seed's run folder
(DIR/s<seed>/...: events.jsonl, summary.json, report.png) instead of a temporary one, so a failed seed
can be read afterwards. `--max-time` 0 = `tailbot sim`'s own default (600 s single, 1200 s multi-object).
Each seed's line is printed as soon as that seed (and all before it) has finished.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import resource
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _children_cpu() -> float:
    """CPU seconds of this process's finished children (the firmware processes of a run)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def one(args: tuple[str, int, bool, float, str, str | None]) -> dict:
    from groundstation.scenario import load_scenario
    from hil.simrun import SimOptions, run_scenario

    scenario, seed, camera, max_time, out, model = args
    sc = load_scenario(scenario)
    t0, c0 = time.process_time(), _children_cpu()
    res = run_scenario(sc, SimOptions(seed=seed, out=f"{out}/s{seed}", camera=camera, max_time=max_time or None,
                                      model=model, progress=False))
    res["cpu_s"] = time.process_time() - t0
    res["fw_cpu_s"] = _children_cpu() - c0
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper_fig3_9")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--no-camera", action="store_true")
    ap.add_argument("--max-time", type=float, default=300.0)
    ap.add_argument("--model", default=None, help="planner model file or shipped name (default: the scenario's)")
    ap.add_argument("--json", default=None, metavar="FILE", help="write the per-seed records to FILE")
    ap.add_argument("--out", default=None, metavar="DIR", help="keep the seeds' run folders under DIR/s<seed>")
    a = ap.parse_args()
    seeds = list(range(a.first_seed, a.first_seed + a.seeds))
    with contextlib.ExitStack() as stack:
        out = a.out or stack.enter_context(tempfile.TemporaryDirectory(prefix="bench-sim-"))
        jobs = [(a.scenario, s, not a.no_camera, a.max_time, out, a.model) for s in seeds]
        t0 = time.perf_counter()
        print(f"{'seed':>4} {'ok':>3} {'err m':>6} {'prims':>5} {'fail':>4} {'repl':>4} {'sim s':>6} {'wall s':>6} "
              f"{'rtf':>5} {'cpu s':>6} {'fw cpu':>6} {'cpu/sim':>7}  reason", flush=True)
        results = []
        with ProcessPoolExecutor(max(1, a.jobs)) as pool:
            for s, r in zip(seeds, pool.map(one, jobs), strict=True):
                results.append(r)
                err = max(r["goal_errors"].values())
                r["cpu_per_sim_s"] = (r["cpu_s"] + r["fw_cpu_s"]) / r["sim_time_s"] if r["sim_time_s"] else 0.0
                print(f"{s:4d} {'yes' if r['success'] else 'NO':>3} {err:6.3f} {r['primitives_executed']:5d} "
                      f"{r.get('failures', 0):4d} {r.get('replans', 0):4d} "
                      f"{r['sim_time_s']:6.1f} {r['wall_time_s']:6.1f} {r['real_time_factor'] or 0:5.2f} "
                      f"{r['cpu_s']:6.1f} {r['fw_cpu_s']:6.1f} {r['cpu_per_sim_s']:7.3f}  {r['reason']}", flush=True)
        total = time.perf_counter() - t0
    ok = sum(r["success"] for r in results)
    walls = [r["wall_time_s"] for r in results]
    errs = [max(r["goal_errors"].values()) for r in results]
    print(f"success {ok}/{len(results)} ({'camera' if not a.no_camera else 'no camera'}, jobs {a.jobs}, "
          f"model {a.model or 'default'}); "
          f"wall median {statistics.median(walls):.1f} s, max {max(walls):.1f} s; "
          f"sim median {statistics.median(r['sim_time_s'] for r in results):.1f} s; "
          f"rtf median {statistics.median(r['real_time_factor'] or 0 for r in results):.2f}; "
          f"cpu per sim s median {statistics.median(r['cpu_per_sim_s'] for r in results):.3f} "
          f"(firmware {statistics.median(r['fw_cpu_s'] / r['sim_time_s'] for r in results if r['sim_time_s']):.3f}); "
          f"final error median {statistics.median(errs):.3f} m, max {max(errs):.3f} m; "
          f"failures median {statistics.median(r.get('failures', 0) for r in results)}, "
          f"replans median {statistics.median(r.get('replans', 0) for r in results)}; total {total:.1f} s")
    if a.json:
        keep = ("success", "reason", "goal_errors", "objects", "primitives", "primitives_executed", "failures",
                "replans", "out_dir", "sim_time_s",
                "wall_time_s", "real_time_factor", "cpu_s", "fw_cpu_s", "cpu_per_sim_s")
        with open(a.json, "w") as f:
            for s, r in zip(seeds, results, strict=True):
                f.write(json.dumps({"seed": s, **{k: r.get(k) for k in keep}}) + "\n")
    return 0 if ok == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())

"""Calibration through the real loop (`hil` executor) vs the in-process `world` executor and the paper.

Prints (1) wall time per run, serial, medians: world vs hil without camera vs hil with camera, ratios
to world measured in the same process; (2) U1 and U2 campaigns of N runs (seed 1, --jobs 2) with
each executor: fitted mean ± sigma (x cm, y cm, file theta rad), rejected runs, and the paper's values.

    .venv/bin/python bench/calib_loop.py [--runs 20] [--timing-runs 4] [--jobs 2]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calibration.fit import fit_primitive  # noqa: E402
from calibration.runner import EXECUTORS, ExecutorOptions, load_executor_plugins, run_campaign, run_seed  # noqa: E402
from groundstation.planning.model_file import read_model_file  # noqa: E402


def per_run(name: str, params: dict, prim: str, n: int) -> list[float]:
    ex = EXECUTORS[name](ExecutorOptions(prim, params=params))
    out = []
    for i in range(n):
        t = time.perf_counter()
        rec = ex(i, run_seed(99, i))
        out.append(time.perf_counter() - t)
        if not rec.ok:
            print(f"  note: {name} {params} run {i} rejected: {rec.reason}")
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--timing-runs", type=int, default=4)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    load_executor_plugins()
    print(f"== wall time per run (serial, {a.timing_runs} U1 runs each, median)")
    base = statistics.median(per_run("world", {}, "U1", a.timing_runs))
    print(f"world                 {base:6.2f} s  1.00x")
    for label, params in (("hil, physics poses", {"camera": False}), ("hil, camera+tracker", {})):
        m = statistics.median(per_run("hil", params, "U1", a.timing_runs))
        print(f"{label:<21} {m:6.2f} s  {m / base:5.2f}x")
    paper = read_model_file("paper")
    with tempfile.TemporaryDirectory() as tmp:
        for prim in ("U1", "U2"):
            p = paper.primitives[prim].displacement
            print(f"== {prim}: {a.runs} runs, seed 1, --jobs {a.jobs}  (x cm, y cm, file theta rad)")
            print(f"paper   mean {np.round(p.mean, 3)}  sigma {np.round(np.sqrt(np.diag(p.cov)), 3)}")
            for name in ("world", "hil"):
                ex = EXECUTORS[name](ExecutorOptions(prim))
                res = run_campaign(ex, a.runs, Path(tmp) / f"{name}.{prim}.jsonl", primitive=prim, base_seed=1,
                                   executor_name=name, jobs=a.jobs)
                fit = fit_primitive(prim, res.records, rotation=ex.rotation)
                g = fit.model.displacement
                print(f"{name:<7} mean {np.round(g.mean, 3)}  sigma {np.round(np.sqrt(np.diag(g.cov)), 3)}  "
                      f"used {fit.used}, rejected {fit.rejected} {fit.rejected_reasons or ''}, "
                      f"wall {res.wall_time_s:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Calibration campaign wall time: 20 runs of U1 and of U2, serial vs parallel (not a test).

Uses the `world` executor (hil.world.World physics, the real U1/U2 recipes) and reports the
median of REPEATS campaigns per backend, the speed-up against serial measured in the same
process, and whether the parallel results equal the serial ones run for run.

    .venv/bin/python bench/calib_campaign.py [--runs 20] [--repeats 3] [--dask] [--executor world|hil]

`--executor hil` times the full loop instead (MicroPython firmware over the simulated radio, virtual
camera + tracker, as `tailbot calibrate primitives --sim` runs by default).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from calibration.fit import fit_primitive  # noqa: E402
from calibration.runner import EXECUTORS, ExecutorOptions, load_executor_plugins, run_campaign  # noqa: E402


def campaign(executor, prim: str, runs: int, **kw) -> tuple[float, tuple]:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = run_campaign(executor, runs, Path(d) / "runs.jsonl", primitive=prim, executor_name="bench", **kw)
        return time.perf_counter() - t0, res.records


def _measured(records: tuple) -> list:
    return [(r.run_index, r.seed, r.displacement, r.robot_end, r.ok) for r in records]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dask", action="store_true", help="also time a dask LocalCluster (2 worker processes)")
    ap.add_argument("--executor", choices=("world", "hil"), default="world")
    a = ap.parse_args()
    cores = os.cpu_count() or 1
    load_executor_plugins()
    print(f"calibration bench: {a.runs} runs per campaign, median of {a.repeats}, {cores} cores, "
          f"{a.executor} executor")
    cluster = None
    if a.dask:
        from distributed import LocalCluster

        cluster = LocalCluster(n_workers=min(2, cores), threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
    try:
        for prim in ("U1", "U2"):
            ex = EXECUTORS[a.executor](ExecutorOptions(prim))
            backends = {"serial": {"jobs": 1}, f"processes x{cores}": {"jobs": cores}}
            if cluster is not None:
                backends["dask LocalCluster"] = {"scheduler": cluster.scheduler_address}
            times: dict[str, list[float]] = {}
            recs: dict[str, tuple] = {}
            for _ in range(a.repeats):
                for name, kw in backends.items():
                    t, r = campaign(ex, prim, a.runs, **kw)
                    times.setdefault(name, []).append(t)
                    recs[name] = r
            base = statistics.median(times["serial"])
            fit = fit_primitive(prim, recs["serial"])
            g = fit.model.displacement
            print(f"{prim}: fitted mean {g.mean.round(3).tolist()} (cm, cm, rad), {fit.used} used / "
                  f"{fit.rejected} rejected, sim time per run {statistics.median(r.duration_s or 0 for r in recs['serial']):.2f} s")
            for name in backends:
                m = statistics.median(times[name])
                same = _measured(recs[name]) == _measured(recs["serial"])     # not the wall-time extras
                print(f"  {name:<20} median {m:7.3f} s  ({m / a.runs * 1000:6.1f} ms/run)  speed-up x{base / m:4.2f}"
                      f"  identical to serial: {same}")
    finally:
        if cluster is not None:
            cluster.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

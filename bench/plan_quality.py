"""Benchmark: the chosen plan's cost as the tree grows, and planning time (Kim 2017 §3.5.3: 250 000 nodes).

For each node count and seed, builds the tree once and prints planning time (tree + search + path
simplifier) and the chosen plan (primitive mix, J1 s, J2, J3, alpha-weighted total) for the preference
settings given, for the planner as shipped and for the same tree builder without steering, with the
earlier 5 % goal bias and without the path simplifier ("plain": the planner of before issue 29 under
today's cost), so both columns score plans with one cost. Medians over seeds at the end.

Usage: .venv/bin/python bench/plan_quality.py [--nodes 2000,20000,100000,250000] [--seeds 1,2,3]
       [--scenario paper_fig3_9] [--model paper] [--alpha 1e-5:0,3e-4:0] [--plain]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from groundstation.planning.planner import Planner  # noqa: E402
from groundstation.planning.search import Weights  # noqa: E402
from groundstation.scenario import load_scenario  # noqa: E402


def _mix(plan) -> str:
    c = Counter(s.name for s in plan.steps)
    return "+".join(f"{c[k]}{k}" for k in sorted(c))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", default="2000,20000,100000,250000")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--scenario", default="paper_fig3_9")
    ap.add_argument("--model", default="paper")
    ap.add_argument("--alpha", default="1e-5:0,1e-4:0,3e-4:0", help="time:safety pairs (accuracy = 1 - both)")
    ap.add_argument("--plain", action="store_true", help="also the plain tree (no steering, 5 %% goal bias, no simplifier)")
    a = ap.parse_args()
    sc = load_scenario(a.scenario)
    sc = replace(sc, planner=replace(sc.planner, model=a.model))
    alphas = [tuple(float(v) for v in p.split(":")) for p in a.alpha.split(",")]
    configs = [("shipped", {}, True)] + ([("plain", {"steer": 0.0, "goal_bias": 0.05}, False)] if a.plain else [])
    summary: dict[tuple, list] = {}
    for n in (int(v) for v in a.nodes.split(",")):
        for seed in (int(v) for v in a.seeds.split(",")):
            for name, knobs, simplify in configs:
                p = Planner(sc, seed=seed, nodes=n, simplify=simplify)
                p.s = replace(p.s, cfg=replace(p.s.cfg, **knobs))
                t0 = time.perf_counter()
                first = p.plan()
                t_plan = time.perf_counter() - t0
                for at, asf in alphas:
                    w = Weights(at, 1.0 - at - asf, asf)
                    t1 = time.perf_counter()
                    plan = first if w == p.s.weights else p.search(w)
                    dt = time.perf_counter() - t1
                    c = plan.costs
                    summary.setdefault((name, n, at, asf), []).append((c.total, t_plan))
                    print(f"{name:7s} nodes {n:6d} seed {seed} alpha ({at:g}, {asf:g}): plan {t_plan:6.2f} s "
                          f"(+{dt:.2f} s re-search)  {_mix(plan):>14s} {len(plan.steps):2d} steps  J1 {c.time:5.0f} s "
                          f"J2 {c.accuracy:5.2f} J3 {c.safety:4.2f}  total {c.total:6.3f}", flush=True)
    print("medians over seeds: config, nodes, alpha -> total cost, planning time (tree + search + simplifier) s")
    for (name, n, at, asf), v in summary.items():
        print(f"  {name:7s} {n:6d} ({at:g}, {asf:g}): {statistics.median(x[0] for x in v):7.3f}  "
              f"{statistics.median(x[1] for x in v):6.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: particle-RRT tree building and search vs OMPL's control.RRT (same primitives).

Prints, for the dissertation's Figure 3.9 scenario (obstacle-free 5.18 x 4.27 m arena, U0/U1/U2):
  * ours, N nodes x P particles: build time, nodes/s, search time (medians of --repeat runs);
  * ours at 1 particle: nodes/s;
  * OMPL control.RRT (PyPI `ompl`) with the same primitives as a Python state propagator (the
    primitive's mean transition, as our 1-particle tree) and a Python validity checker: nodes/s;
    or, if `ompl` cannot be imported, a plain-Python RRT loop with the same propagator;
  * the ratio of our 1-particle node rate to the baseline's, measured in the same run.

Usage: .venv/bin/python bench/rrt.py [--nodes 250000] [--particles 50] [--repeat 3] [--baseline-nodes N]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

# bench/ holds other benchmarks named like our packages (bench/hil.py): keep it off the import path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from groundstation.planning.geometry import Workspace  # noqa: E402
from groundstation.planning.models import load_model  # noqa: E402
from groundstation.planning.rrt import TreeConfig, build_tree, make_actions  # noqa: E402
from groundstation.planning.search import GoalRegion, Weights, cost_to_come, search  # noqa: E402
from groundstation.scenario import load_scenario  # noqa: E402

START = np.array([-1.0, 1.0, 0.0])
ROBOT = np.array([-1.6, 1.0, 0.0])
GOAL = GoalRegion((1.0, -1.0), 0.30, math.pi, math.pi / 2)


def ours(nodes: int, particles: int, seed: int) -> dict:
    sc = load_scenario("paper_fig3_9")
    model = load_model("paper")
    ws = Workspace.from_arena(sc.arena)
    acts = make_actions(model, ("U0", "U1", "U2"))
    cfg = TreeConfig(nodes=nodes, particles=particles)
    t0 = time.perf_counter()
    tree = build_tree(START, ROBOT, ws, model, acts, cfg, np.random.default_rng(seed),
                      goal=np.array([1.0, -1.0, math.pi]))
    build = time.perf_counter() - t0
    t0 = time.perf_counter()
    costs = cost_to_come(tree)
    res = search(tree, GOAL, Weights(2e-5, 1.0, 0.0), costs=costs)
    srch = time.perf_counter() - t0
    return {"build": build, "search": srch, "nodes": tree.n, "rate": tree.n / build,
            "found": res is not None, "steps": len(res.path) - 1 if res else 0,
            "mb": (tree.particles.nbytes + tree.weights.nbytes) / 1e6}


class Transition:
    """The primitives' mean transitions as scalar Python code (what a Python propagator would run)."""

    def __init__(self):
        model = load_model("paper")
        self.r = model.object_radius
        self.prims = [model.primitive(n) for n in ("U0", "U1", "U2")]
        self.half = (5.18 / 2 - self.r, 4.27 / 2 - self.r)

    def __call__(self, x, y, th, a, phi, frac):
        p = self.prims[min(int(a), 2)]
        if p.kind == "analytic":
            d = p.d_range[0] + frac * (p.d_range[1] - p.d_range[0])
            dx, dy, dth = d, 0.0, p.measured_sense * 2.0 * d / self.r
        else:
            dx, dy, dth = float(p.mean[0]), float(p.mean[1]), float(p.mean[2])
        c, s = math.cos(phi), math.sin(phi)
        return x + c * dx - s * dy, y + s * dx + c * dy, (th + dth) % (2 * math.pi)

    def valid(self, x, y):
        return abs(x) <= self.half[0] and abs(y) <= self.half[1]


_OMPL_SEEDED = False


def ompl_rrt(nodes: int, cap_s: float, seed: int) -> dict:
    from ompl import base as ob
    from ompl import control as oc
    from ompl import util as ou

    global _OMPL_SEEDED
    if not _OMPL_SEEDED and hasattr(ou, "RNG") and hasattr(ou.RNG, "setSeed"):
        ou.RNG.setSeed(seed)            # OMPL allows one global seed per process
        _OMPL_SEEDED = True
    if hasattr(ou, "setLogLevel") and hasattr(ou, "LogLevel"):
        ou.setLogLevel(ou.LogLevel.LOG_WARN)
    tr = Transition()
    space = ob.SE2StateSpace()
    b = ob.RealVectorBounds(2)
    b.setLow(0, -tr.half[0])
    b.setHigh(0, tr.half[0])
    b.setLow(1, -tr.half[1])
    b.setHigh(1, tr.half[1])
    space.setBounds(b)
    cs = oc.RealVectorControlSpace(space, 3)           # primitive selector, phi, U0's d fraction
    cb = ob.RealVectorBounds(3)
    for i, (lo, hi) in enumerate(((0.0, 3.0), (0.0, 2 * math.pi), (0.0, 1.0))):
        cb.setLow(i, lo)
        cb.setHigh(i, hi)
    cs.setBounds(cb)
    ss = oc.SimpleSetup(cs)
    ss.setStateValidityChecker(lambda s: tr.valid(s.getX(), s.getY()))

    def propagate(start, control, duration, result):
        x, y, th = tr(start.getX(), start.getY(), start.getYaw(), control[0], control[1], control[2])
        result.setX(x)
        result.setY(y)
        result.setYaw(th if th <= math.pi else th - 2 * math.pi)

    ss.setStatePropagator(propagate)
    st = space.allocState()
    st.setX(float(START[0]))
    st.setY(float(START[1]))
    st.setYaw(float(START[2]))
    g = space.allocState()
    g.setX(1.0)
    g.setY(-1.0)
    g.setYaw(math.pi)
    ss.setStartAndGoalStates(st, g, 1e-9)              # never reached: grow until `nodes`
    si = ss.getSpaceInformation()
    si.setPropagationStepSize(1.0)
    si.setMinMaxControlDuration(1, 1)
    planner = oc.RRT(si)
    planner.setGoalBias(0.05)
    ss.setPlanner(planner)
    ss.setup()
    spent, count = 0.0, 1
    while count < nodes and spent < cap_s:
        chunk = max(0.2, min(2.0, (nodes - count) / max(count / max(spent, 1e-9), 1.0) * 1.05)) if spent else 1.0
        t0 = time.perf_counter()
        ss.solve(chunk)
        spent += time.perf_counter() - t0
        pd = ob.PlannerData(si)
        planner.getPlannerData(pd)
        count = pd.numVertices()
    return {"name": "OMPL control.RRT (Python propagator)", "nodes": count, "time": spent, "rate": count / spent}


def plain_python_rrt(nodes: int, seed: int) -> dict:
    """Fallback baseline: one-sample-at-a-time RRT in plain Python + numpy nearest neighbour."""
    tr = Transition()
    rng = np.random.default_rng(seed)
    pts = np.zeros((nodes, 4))
    pts[0] = [START[0], START[1], 0.15 * math.cos(START[2]), 0.15 * math.sin(START[2])]
    n = 1
    t0 = time.perf_counter()
    while n < nodes:
        a, phi, frac = int(rng.integers(0, 3)), rng.uniform(0, 2 * math.pi), rng.random()
        xr, yr, thr = rng.uniform(-tr.half[0], tr.half[0]), rng.uniform(-tr.half[1], tr.half[1]), rng.uniform(0, 6.28)
        q = np.array([xr, yr, 0.15 * math.cos(thr), 0.15 * math.sin(thr)])
        i = int(np.argmin(((pts[:n] - q) ** 2).sum(1)))
        th = math.atan2(pts[i, 3], pts[i, 2])
        x, y, th2 = tr(pts[i, 0], pts[i, 1], th, a, phi, frac)
        if tr.valid(x, y):
            pts[n] = [x, y, 0.15 * math.cos(th2), 0.15 * math.sin(th2)]
            n += 1
    dt = time.perf_counter() - t0
    return {"name": "plain-Python RRT", "nodes": n, "time": dt, "rate": n / dt}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nodes", type=int, default=250_000)
    ap.add_argument("--particles", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline-nodes", type=int, default=None, help="nodes for the baseline (default --nodes)")
    ap.add_argument("--baseline-cap", type=float, default=120.0, help="seconds cap for the baseline")
    args = ap.parse_args()
    print(f"cores available: {len(os.sched_getaffinity(0))}; numpy {np.__version__}; python {sys.version.split()[0]}")

    runs = [ours(args.nodes, args.particles, seed) for seed in range(1, args.repeat + 1)]
    b = statistics.median(r["build"] for r in runs)
    s = statistics.median(r["search"] for r in runs)
    each = ", ".join(f"{r['build']:.2f}" for r in runs)
    print(f"ours {args.nodes} nodes x {args.particles} particles: build median {b:.2f} s "
          f"(runs {each}), {args.nodes / b:,.0f} nodes/s, "
          f"search median {s * 1000:.0f} ms, particle arrays {runs[0]['mb']:.0f} MB, "
          f"goal found {all(r['found'] for r in runs)}")
    one = [ours(args.nodes, 1, seed) for seed in range(1, args.repeat + 1)]
    rate1 = statistics.median(r["rate"] for r in one)
    print(f"ours {args.nodes} nodes x 1 particle: {rate1:,.0f} nodes/s (median of {len(one)})")

    bn = args.baseline_nodes or args.nodes
    try:
        import ompl  # noqa: F401
        base = [ompl_rrt(bn, args.baseline_cap, seed) for seed in range(1, args.repeat + 1)]
    except ImportError as exc:
        print(f"ompl not importable ({exc}); using the plain-Python baseline")
        base = [plain_python_rrt(min(bn, 20_000), seed) for seed in range(1, args.repeat + 1)]
    brate = statistics.median(r["rate"] for r in base)
    each = ", ".join(f"{r['rate']:,.0f}" for r in base)
    print(f"{base[0]['name']}: {base[0]['nodes']:,} nodes in {base[0]['time']:.2f} s, "
          f"median {brate:,.0f} nodes/s (runs {each})")
    print(f"ratio ours(1 particle) / baseline node rate: {rate1 / brate:.2f}x; "
          f"ours({args.particles} particles) / baseline: {args.nodes / b / brate:.2f}x")
    print(f"target 250,000 x 50 <= 60 s: {'met' if b <= 60 else 'NOT met'} ({b:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

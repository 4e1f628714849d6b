"""Derivation of the cost units (search.TIME_SCALE, SAFETY_SCALE) from a model's own statistics.

Prints, for the scenario's model (default: paper_fig3_9 with the dissertation's model), per primitive
the mean time and transition unreliability (J2) per metre of object travel from a built tree, the
goal term (1 - closeness) of U1-only and U2-only goal nodes, the break-even alpha_time of U0 vs U1 and
U1 vs U2 per unit of TIME_SCALE, and the TIME_SCALE that puts those break-evens at the geometric
middles of the dissertation's windows (U0 at 1e-5 / U1 at 1e-4: 3.2e-5; U1 at 1e-4 / U2 at 3e-4:
1.7e-4), then the SAFETY_SCALE window from Figure 3.15 (Path-1 84 s / 40 % collisions vs Path-2
110 s / 0 %, Path-2 one U1 and one U2 longer) and its geometric middle.

Usage: .venv/bin/python bench/cost_units.py [--nodes 20000] [--seed 1] [--scenario paper_fig3_9] [--model paper]
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from groundstation.planning.planner import Planner  # noqa: E402
from groundstation.planning.search import SAFETY_SCALE, TIME_SCALE, goal_closeness, in_goal  # noqa: E402
from groundstation.scenario import load_scenario  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--scenario", default="paper_fig3_9")
    ap.add_argument("--model", default="paper")
    a = ap.parse_args()
    sc = load_scenario(a.scenario)
    sc = replace(sc, planner=replace(sc.planner, model=a.model))
    p = Planner(sc, seed=a.seed, nodes=a.nodes, simplify=False)
    p.plan()
    t = p.tree
    n = t.n
    per_m = {}
    print(f"{a.scenario}, model {a.model}, {n} nodes, seed {a.seed}")
    print(f"{'primitive':9s} {'s/step':>7s} {'J2/step':>8s} {'m/step':>7s} {'s/m':>6s} {'J2/m':>6s}")
    for a_i, act in enumerate(t.actions):
        sel = np.flatnonzero(t.action[1:n] == a_i) + 1
        d = np.hypot(*(t.state[sel, :2] - t.state[t.parent[sel], :2]).T).mean()
        ts, js = t.time[sel].mean(), t.acc[sel].mean()
        per_m[act.primitive.name] = (ts / d, js / d)
        print(f"{act.label:9s} {ts:7.1f} {js:8.3f} {d:7.3f} {ts / d:6.1f} {js / d:6.3f}")
    goal = p.s.goal
    g = np.flatnonzero(in_goal(t.state[:n], goal))
    term = {}
    for a_i, act in enumerate(t.actions):
        fam = g[t.family[g] == a_i]
        if fam.size:
            term[act.primitive.name] = float(np.median(1.0 - goal_closeness(t, fam, goal)))
    print("goal term 1 - closeness (median of single-primitive goal nodes):",
          ", ".join(f"{k} {v:.2f}" for k, v in term.items()))
    dist = math.dist(sc.object(sc.task.object).pose[:2], goal.position)
    (t0, j0), (t1, j1), (t2, j2) = per_m["U0"], per_m["U1"], per_m["U2"]
    g12 = (term.get("U2", 0.0) - term.get("U1", 0.0)) / dist
    be01 = (j1 - j0) / (t0 - t1)                # alpha_time * TIME_SCALE at the U0 / U1 break-even
    be12 = (j2 - j1 + g12) / (t1 - t2)
    print(f"break-even alpha_time x TIME_SCALE: U0/U1 {be01:.2e}, U1/U2 {be12:.2e} (goal term {g12:+.3f}/m)")
    if be01 <= 0 or be12 <= 0:
        print("no break-even: U1 is dominated (as slow per metre as U0, or less accurate per metre than U2), "
              "so no TIME_SCALE gives a U1 regime with this model")
        return 0
    k_a, k_b = be01 / math.sqrt(1e-5 * 1e-4), be12 / math.sqrt(1e-4 * 3e-4)
    print(f"TIME_SCALE putting them at 3.2e-5 and 1.7e-4: {k_a:.1f} and {k_b:.1f} per s; geometric mean "
          f"{math.sqrt(k_a * k_b):.1f} (shipped {TIME_SCALE:g})")
    print(f"TIME_SCALE window where 1e-5 is U0, 1e-4 U1 and 3e-4 U2 per metre: {be12 / 3e-4:.1f} .. "
          f"{min(be01 / 1e-5, be12 / 1e-4):.1f}; the U1/U2 break-even at 2e-4 (the mix): {be12 / 2e-4:.1f}")
    # Figure 3.15: Path-1 (3e-4, 0.1) 84 s, 40 % collisions; Path-2 (3e-4, 0.4) 110 s, 0 %, one U1 + one U2 more
    k1 = TIME_SCALE
    dT, dR = 110.0 - 84.0, 0.4
    acc, act = t.acc[1:n], t.action[1:n]
    dA = float(acc[act == 1].mean() + acc[act == 2].mean())
    lo = (3e-4 * k1 * dT + 0.5997 * dA) / (0.4 * dR)
    hi = (3e-4 * k1 * dT + 0.8997 * dA) / (0.1 * dR)
    print(f"SAFETY_SCALE window from Figure 3.15 (dJ2 of the extra U1 + U2 = {dA:.2f}): {lo:.1f} .. {hi:.1f}; "
          f"geometric middle {math.sqrt(lo * hi):.1f} (shipped {SAFETY_SCALE:g})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

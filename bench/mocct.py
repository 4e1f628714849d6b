"""MOCCT benchmark: state-space growth (Fig 4.5a), per-algorithm time/expansions (Fig 4.5b/c),
and the dissertation's three scenarios beside the published Matlab figures.

Run: .venv/bin/python bench/mocct.py [--budget S] [--seeds K] [--quick]
Random instances follow §4.5.1: 3 m x 3 m, F1 (all objects to g1), C1 = 1, C2 = 3, L = 1 m.
Every case gets a time budget; a case over budget is reported as "> budget" and larger cases
of that algorithm are skipped (said so in the table).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from groundstation.mocct import SearchLimit, plan_multi  # noqa: E402
from groundstation.mocct.instances import random_scenario  # noqa: E402
from groundstation.mocct.model import Options, build_problem  # noqa: E402
from groundstation.mocct.search import Space  # noqa: E402
from groundstation.scenario import load_scenario  # noqa: E402

ALGOS = ("exact", "basic", "ons", "anytime")


def reachable_states(n: int, seed: int, budget: float, staging: bool = False) -> tuple[int, bool]:
    """Breadth-first count of canonical states reachable from the root (no goal test)."""
    space = Space(build_problem(random_scenario(n, 2, seed=seed), options=Options(staging=staging)))
    t0 = time.perf_counter()
    root = space.root()
    seen = {space.key(root)}
    frontier = [root]
    while frontier:
        nxt = []
        for s in frontier:
            for _, child, _ in space.successors(s):
                k = space.key(child)
                if k not in seen:
                    seen.add(k)
                    nxt.append(child)
            if time.perf_counter() - t0 > budget:
                return len(seen), False
        frontier = nxt
    return len(seen), True


def growth(args) -> None:
    print("\n## State-space growth (Fig 4.5a): reachable canonical states, m=2, C1=1, C2=3, L=1 m")
    print("   goal-only = our default (transfers end at goals); staging = transfers to any object site too")
    print(f"{'n':>3} {'goal-only':>10} {'staging':>10}   dissertation: > 1e6 states at n=6 (L = 100 cm)")
    for n in range(4, 9):
        row = []
        for staging in (False, True):
            res = [reachable_states(n, s, args.growth_budget, staging) for s in range(args.seeds)]
            med = statistics.median(c for c, _ in res)
            done = all(ok for _, ok in res)
            row.append(f"{med:>10.0f}" if done else f"{'>' + str(int(med)):>10}")
        print(f"{n:>3} {row[0]} {row[1]}")
        sys.stdout.flush()
    print(f"   '>N' = the {args.growth_budget:g} s budget ran out after N states")


def algorithms(args) -> None:
    print(f"\n## Algorithms on random instances (median of {args.seeds} seeds; budget {args.budget:g} s per run)")
    print(f"{'n':>3} {'m':>2} | " + " | ".join(f"{a:>22}" for a in ALGOS) + " | basic/exact exp | ons/opt cost | anytime gap")
    print(f"{'':>6} | " + " | ".join(f"{'time s':>9} {'expanded':>12}" for _ in ALGOS) + " |")
    skip: dict[str, tuple[int, int]] = {}
    ms = (2,) if args.quick else tuple(args.robots)
    ns = range(4, 9) if args.quick else range(4, 13)
    for m in ms:
        for n in ns:
            cells, meds = [], {}
            for algo in ALGOS:
                s = skip.get(algo)
                if s and (n >= s[0] and m >= s[1]):
                    cells.append(f"{'skipped':>22}")
                    continue
                times, exps, costs, gaps, over = [], [], [], [], False
                for seed in range(args.seeds):
                    sc = random_scenario(n, m, seed=seed)
                    t0 = time.perf_counter()
                    try:
                        plan = plan_multi(sc, algo, time_limit=args.budget)
                    except SearchLimit:
                        over = True
                        break
                    times.append(time.perf_counter() - t0)
                    exps.append(plan.expanded_states)
                    costs.append(plan.cost)
                    gaps.append((plan.cost - (plan.lower_bound or 0.0)) / plan.cost if plan.cost else 0.0)
                if over:
                    cells.append(f"{'> budget':>22}")
                    skip[algo] = (n, m)
                    continue
                meds[algo] = (statistics.median(times), statistics.median(exps), costs, statistics.median(gaps))
                cells.append(f"{meds[algo][0]:>9.3f} {meds[algo][1]:>12.0f}")
            ratio = gap = ""
            if "exact" in meds and "basic" in meds:
                ratio = f"{meds['basic'][1] / max(meds['exact'][1], 1):.2f}"
            opt = meds.get("exact") or meds.get("basic")
            if opt and "ons" in meds:
                gap = f"{statistics.median(o / b for o, b in zip(meds['ons'][2], opt[2], strict=True)):.3f}"
            agap = f"{100 * meds['anytime'][3]:.1f}%" if "anytime" in meds else ""
            print(f"{n:>3} {m:>2} | " + " | ".join(cells) + f" | {ratio:>15} | {gap:>12} | {agap:>12}")
            sys.stdout.flush()
    if skip:
        print("skipped: once an algorithm exceeds the budget at (n, m), larger n at that m or more robots are "
              "not run: " + ", ".join(f"{a} from n={n}, m={m}" for a, (n, m) in skip.items()))


PAPER = [
    # scenario, mode, algo, the dissertation's Matlab time (s) and states (ONS on an i7 3.2 GHz)
    ("paper_fig4_6", "single", "ons", "349 s / 4404 states"),
    ("paper_fig4_6", "pair", "ons", "123 s / 1684 states"),
    ("paper_fig4_6", "both", "ons", "24 s / 691 states"),
    ("paper_fig4_6", "both", "basic", "-"),
    ("paper_f2", "both", "ons", "26.4 s / 517 states"),
    ("paper_f2b", "both", "ons", "12.5 s / 223 states"),
    ("paper_f2", "both", "basic", "-"),
    ("paper_f3", "both", "ons", "1353 s / 4469 states"),
    ("paper_f3", "both", "anytime", "-"),
]


def scenarios(args) -> None:
    print("\n## Dissertation scenarios (ours: Python, this machine; theirs: Matlab + SMT)")
    print(f"{'scenario':>13} {'mode':>6} {'algo':>8} {'time s':>8} {'expanded':>9} {'cost m':>8} {'steps':>5} "
          f"{'bound':>7}  dissertation")
    for name, mode, algo, theirs in PAPER:
        sc = load_scenario(name)
        t0 = time.perf_counter()
        try:
            plan = plan_multi(sc, algo, mode=mode, time_limit=args.budget)
        except SearchLimit:
            print(f"{name:>13} {mode:>6} {algo:>8} {'> budget':>8}")
            continue
        dt = time.perf_counter() - t0
        lb = "" if plan.lower_bound is None else f"{plan.lower_bound:.2f}"
        print(f"{name:>13} {mode:>6} {algo:>8} {dt:>8.3f} {plan.expanded_states:>9} {plan.cost:>8.3f} "
              f"{len(plan.steps):>5} {lb:>7}  {theirs}")
        sys.stdout.flush()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=20.0, help="seconds per planning run (default 20)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--growth-budget", type=float, default=20.0, help="seconds per state count (default 20)")
    ap.add_argument("--quick", action="store_true", help="m = 2 and n <= 8 only")
    ap.add_argument("--robots", type=int, nargs="+", default=[2, 3, 4, 5, 6], help="values of m (default 2..6)")
    ap.add_argument("--parts", nargs="+", default=["scenarios", "growth", "algorithms"],
                    choices=["scenarios", "growth", "algorithms"])
    args = ap.parse_args()
    for part in args.parts:
        {"scenarios": scenarios, "growth": growth, "algorithms": algorithms}[part](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())

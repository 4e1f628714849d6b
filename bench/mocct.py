"""MOCCT benchmark: state-space growth (Fig 4.5a), per-algorithm time/expansions (Fig 4.5b/c),
the dissertation's scenarios beside the published Matlab figures, and seeded random families.

Run: .venv/bin/python bench/mocct.py [--budget S] [--seeds K] [--quick] [--parts ...]
Random instances follow §4.5.1: 3 m x 3 m, F1 (all objects to g1), C1 = 1, C2 = 3, L = 1 m.
Every case gets a time budget; a case over budget is reported as "> budget" and larger cases
of that algorithm are skipped (said so in the table).

`--parts families` (issue 17): the F3 family (n objects and 3 goals uniform in 3 m x 3 m, all m
robots on g1, L = 0.5 m, C1 = 1, C2 = 5, both, max) at 10/4 and 20/6, `--family-seeds` seeds each.
Per algorithm: median/max time, expanded states, time per state, cost / best known lower bound
(the larger of the plan's own certified bound and anytime's), and an independent F3 check of the
final sites; uncommitted ONS (the fallback when the committed arrangement is blocked) on
`--fallback-seeds` seeds.  `--baseline REV` also runs the same instances on the code of git revision REV (a
`git archive` copy, in a subprocess, capped at `--baseline-budget` s per run) in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

if "--worker" not in sys.argv:  # a worker imports the tree its PYTHONPATH names (this one or a baseline copy)
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from groundstation.mocct import SearchLimit, plan_multi  # noqa: E402
from groundstation.mocct.instances import random_scenario  # noqa: E402
from groundstation.mocct.model import Options, build_problem  # noqa: E402
from groundstation.mocct.space import Space  # noqa: E402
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
    ("paper_split", "both", "ons", "-"),
    ("paper_split", "both", "basic", "-"),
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


FAMILIES = ((10, 4), (20, 6))


def _worker(path: str, algo: str, budget: float) -> int:
    """Subprocess mode: plan every pickled scenario in `path` and print one JSON line each."""
    with open(path, "rb") as fh:
        scenarios = pickle.load(fh)
    for sc in scenarios:
        if algo == "ons-uncommitted":
            print(json.dumps(_uncommitted(sc, budget)), flush=True)
            continue
        t0 = time.perf_counter()
        try:
            plan = plan_multi(sc, algo, time_limit=budget)
            rec = {"name": sc.name, "ok": True, "time": time.perf_counter() - t0, "expanded": plan.expanded_states,
                   "cost": plan.cost, "bound": plan.lower_bound, "final": plan.final_sites}
        except SearchLimit as exc:
            rec = {"name": sc.name, "ok": False, "time": time.perf_counter() - t0, "expanded": exc.expanded,
                   "cost": None, "bound": exc.bound, "final": None}
        print(json.dumps(rec), flush=True)
    return 0


def _uncommitted(sc, budget: float) -> dict:
    """ONS's last resort (no committed arrangement; the path a blocked arrangement falls back to)."""
    import inspect

    from groundstation.mocct import plan as plan_mod
    from groundstation.mocct.search import best_first

    P = build_problem(sc)
    kw = {}
    if "dive_after" in inspect.signature(best_first).parameters:
        kw["dive_after"] = plan_mod.ons_dive_after(P.n, P.m)
    t0 = time.perf_counter()
    try:
        res = best_first(Space(P, ons=True), weight=Options().ons_weight, time_limit=budget, **kw)
    except SearchLimit as exc:
        return {"name": sc.name, "ok": False, "time": time.perf_counter() - t0, "expanded": exc.expanded,
                "cost": None, "bound": None, "final": None}
    dt = time.perf_counter() - t0
    if res is None:
        return {"name": sc.name, "ok": False, "time": dt, "expanded": 0, "cost": None, "bound": None, "final": None}
    final = {o: P.site_ids[site] for o, site in zip(P.objects, res.states[-1].locs, strict=True)}
    return {"name": sc.name, "ok": True, "time": dt, "expanded": res.expanded, "cost": res.cost, "bound": None,
            "final": final}


def _run_batch(scenarios, algo: str, budget: float, root: Path) -> list[dict]:
    """Run `_worker` under the groundstation package found at `root` (this tree or a baseline copy)."""
    with tempfile.NamedTemporaryFile(suffix=".pkl", delete=False) as fh:
        pickle.dump(list(scenarios), fh)
    env = dict(os.environ, PYTHONPATH=str(root))
    try:
        out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", fh.name, algo, str(budget)],
                             env=env, capture_output=True, text=True, check=True, cwd=str(root))
    finally:
        os.unlink(fh.name)
    return [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]


def _f3_holds(final: dict[str, str]) -> bool:
    """F3 from the final sites alone (independent of the planner's formula code)."""
    n1, n2, n3 = (sum(1 for s in final.values() if s == g) for g in ("g1", "g2", "g3"))
    return 0 < n2 < n1 and n3 == n1 + n2


def _baseline_tree(rev: str) -> Path:
    """A copy of revision `rev`'s packages (or `rev` itself when it is a directory holding them)."""
    if Path(rev).is_dir():
        return Path(rev).resolve()
    here = Path(__file__).resolve().parent.parent
    dest = Path(tempfile.mkdtemp(prefix="mocct-baseline-"))
    tar = subprocess.run(["git", "-C", str(here), "archive", rev, "groundstation", "protocol", "calibration", "hil"],
                         capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=tar, check=True)
    return dest


def _summary(label: str, recs: list[dict], bounds: dict[str, float], budget: float) -> str:
    done = [r for r in recs if r["ok"]]
    times = [r["time"] for r in recs]
    per_state = [r["time"] / max(r["expanded"], 1) for r in recs]
    over = len(recs) - len(done)
    ratios = [r["cost"] / bounds[r["name"]] for r in done if bounds.get(r["name"], 0) > 0]
    valid = sum(1 for r in done if _f3_holds(r["final"]))
    med_t = statistics.median(times)
    max_t = f"{max(times):.2f}" + ("+" if over else "")
    ratio = f"{statistics.median(ratios):.3f}/{max(ratios):.3f}" if ratios else "-"
    return (f"{label:>24} {med_t:>8.2f} {max_t:>8} {statistics.median(r['expanded'] for r in recs):>8.0f} "
            f"{1000 * statistics.median(per_state):>10.1f} {over:>5} {valid:>3}/{len(done):<3} {ratio:>13}")


def families(args) -> None:
    from groundstation.mocct.instances import f3_family

    here = Path(__file__).resolve().parent.parent
    base = _baseline_tree(args.baseline) if args.baseline else None
    for n, m in FAMILIES:
        seeds = range(args.family_seeds)
        scs = [f3_family(n, m, seed=s) for s in seeds]
        print(f"\n## F3 family n={n}, m={m}: {len(scs)} seeds (3 m x 3 m, robots on g1, L=0.5, C1=1, C2=5, both, max)")
        print(f"{'algorithm':>24} {'med s':>8} {'max s':>8} {'med exp':>8} {'ms/state':>10} {'over':>5} "
              f"{'F3 ok':>7} {'cost/bound':>13}")
        ons = _run_batch(scs, "ons", args.budget, here)
        anyt = _run_batch(scs[: args.anytime_seeds], "anytime", args.anytime_budget, here)
        bounds = {r["name"]: r["bound"] or 0.0 for r in ons}
        for r in anyt:
            bounds[r["name"]] = max(bounds.get(r["name"], 0.0), r["bound"] or 0.0)
        rows = [("ons (this tree)", ons, args.budget)]
        rows.append((f"anytime {args.anytime_budget:g}s ({len(anyt)} seeds)", anyt, args.anytime_budget))
        few = scs[: args.fallback_seeds]
        if few:
            rows.append((f"uncommitted ({len(few)} seeds)", _run_batch(few, "ons-uncommitted", args.budget, here),
                         args.budget))
        if base is not None:
            old = _run_batch(scs, "ons", args.baseline_budget, base)
            rows.insert(0, (f"ons @ {Path(args.baseline).name[:10]}", old, args.baseline_budget))
            if few and n <= 10:  # the baseline's uncommitted ONS overruns its budget badly at 20/6 (minutes per seed)
                rows.insert(1, (f"uncommitted @ {Path(args.baseline).name[:7]}",
                                _run_batch(few, "ons-uncommitted", args.baseline_budget, base), args.baseline_budget))
        for label, recs, budget in rows:
            print(_summary(label, recs, bounds, budget))
            sys.stdout.flush()
        if base is not None:
            t_old = statistics.median(r["time"] for r in old)
            t_new = statistics.median(r["time"] for r in ons)
            common = [(a, b) for a, b in zip(old, ons, strict=True) if a["ok"] and b["ok"]]
            ratios = [b["cost"] / a["cost"] for a, b in common]
            cost = statistics.median(ratios) if common else float("nan")
            better = sum(1 for r in ratios if r < 1 - 1e-9)
            worse = sum(1 for r in ratios if r > 1 + 1e-9)
            spread = f", min {min(ratios):.3f}, max {max(ratios):.3f}" if ratios else ""
            print(f"   median time ratio baseline/this tree: {t_old / t_new:.1f}x; cost this/baseline (both finished, "
                  f"{len(common)} seeds): median {cost:.3f}{spread}; {better} cheaper, {worse} dearer, "
                  f"{len(common) - better - worse} equal")
    print("   'over' = runs that hit the budget (their time counts as the budget; max shown with '+');"
          " cost/bound = median/max of cost over the best certified lower bound")


def main() -> int:
    if len(sys.argv) == 5 and sys.argv[1] == "--worker":
        return _worker(sys.argv[2], sys.argv[3], float(sys.argv[4]))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=20.0, help="seconds per planning run (default 20)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--growth-budget", type=float, default=20.0, help="seconds per state count (default 20)")
    ap.add_argument("--quick", action="store_true", help="m = 2 and n <= 8 only")
    ap.add_argument("--robots", type=int, nargs="+", default=[2, 3, 4, 5, 6], help="values of m (default 2..6)")
    ap.add_argument("--parts", nargs="+", default=["scenarios", "growth", "algorithms"],
                    choices=["scenarios", "growth", "algorithms", "families"])
    ap.add_argument("--family-seeds", type=int, default=50, help="seeds per random F3 family (default 50)")
    ap.add_argument("--anytime-seeds", type=int, default=10, help="seeds per family that also run anytime")
    ap.add_argument("--anytime-budget", type=float, default=5.0, help="anytime's budget per family run (s)")
    ap.add_argument("--baseline", metavar="REV", default=None,
                    help="also run the families on git revision REV's code, or on the tree in directory REV "
                         "(before/after in one run)")
    ap.add_argument("--baseline-budget", type=float, default=30.0, help="budget per baseline run (s)")
    ap.add_argument("--fallback-seeds", type=int, default=5,
                    help="seeds per family that also run uncommitted ONS (the blocked-arrangement fallback)")
    args = ap.parse_args()
    parts = {"scenarios": scenarios, "growth": growth, "algorithms": algorithms, "families": families}
    for part in args.parts:
        parts[part](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Reliability figures: the default scenario over N seeds with no faults (baseline, same run) and
with --link-loss 0.2 --link-corrupt 0.01, plus an outage + reboot sweep; and codec fuzzing at
10^6 frames. Prints per-condition success rate, median goal error, primitives, recoveries, and
scripts run twice (from each car's persisted exactly-once journal; must be 0).

Run: .venv/bin/python bench/reliability.py [--seeds 10] [--max-time 300] [--jobs 2] [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "reliability"))

CONDITIONS = {
    "baseline": {},
    "loss20+corrupt1": {"link_loss": 0.2, "link_corrupt": 0.01},
    "outage5s+reboot": {"link_outage": ["20:5"], "reboot": ["r1@60"]},
}


def one(args: tuple[str, int, float, str]) -> dict:
    cond, seed, max_time, tmp = args
    from groundstation.scenario import load_scenario
    from hil.faults import plan_from_args
    from hil.simrun import SimOptions, run_scenario

    sc = load_scenario(None)
    plan = plan_from_args(seed=seed, **CONDITIONS[cond])
    t0 = time.perf_counter()
    res = run_scenario(sc, SimOptions(seed=seed, out=f"{tmp}/{cond}-{seed}", camera=False, max_time=max_time,
                                      progress=False, faults=plan))
    res["cond"] = cond
    res["wall"] = time.perf_counter() - t0
    return res


def summarise(cond: str, rs: list[dict]) -> str:
    ok = sum(r["success"] for r in rs)
    err = statistics.median(next(iter(r["goal_errors"].values())) for r in rs)
    prims = statistics.median(r["primitives_executed"] for r in rs)
    rec = sum(r.get("recoveries", 0) for r in rs)
    dup = sum(len(r["duplicate_runs"]) for r in rs)
    scripts = sum(len(j) for r in rs for j in r["exec_runs"].values())
    t_ok = [r["sim_time_s"] for r in rs if r["success"]]
    t = f"{statistics.median(t_ok):6.1f}" if t_ok else "     -"
    return (f"{cond:<18} {ok:>2}/{len(rs):<3} {err:9.3f} {prims:6.1f} {t} {rec:5d} {scripts:7d} {dup:5d}"
            f"  {statistics.median(r['wall'] for r in rs):6.1f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--max-time", type=float, default=300.0, help="simulated seconds per run")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="2 seeds, 60 s runs (a smoke test of the bench)")
    ap.add_argument("--conditions", default=",".join(CONDITIONS), help="comma list of " + ", ".join(CONDITIONS))
    a = ap.parse_args()
    seeds, max_time = (2, 60.0) if a.quick else (a.seeds, a.max_time)
    conds = [c for c in a.conditions.split(",") if c]
    for c in conds:
        if c not in CONDITIONS:
            ap.error(f"unknown condition {c!r}; known: {', '.join(CONDITIONS)}")

    from rel_helpers import fuzz_codec

    t0 = time.perf_counter()
    fz = fuzz_codec(1_000_000, seed=11)
    print(f"codec fuzz: 10^6 frames in {time.perf_counter() - t0:.1f} s; decoded {fz['decoded']} of "
          f"{fz['valid_sent']} valid, {fz['phantoms']} phantoms, stats {fz['stats']}")

    with tempfile.TemporaryDirectory(prefix="tailbot-bench-rel-") as tmp:
        jobs = [(c, s, max_time, tmp) for c in conds for s in range(1, seeds + 1)]
        with ProcessPoolExecutor(max_workers=a.jobs) as pool:
            results = list(pool.map(one, jobs))
    print(f"\ndefault scenario, {seeds} seeds, {max_time:g} s simulated per run, --no-camera")
    print(f"{'condition':<18} {'succ':<6} {'goal err':>9} {'prims':>6} {'t_ok':>6} {'recov':>5} {'scripts':>7}"
          f" {'dupes':>5}  {'wall s':>6}")
    by = {c: [r for r in results if r["cond"] == c] for c in conds}
    for c in conds:
        print(summarise(c, by[c]))
    if "baseline" in by and by["baseline"]:
        base = sum(r["success"] for r in by["baseline"]) / len(by["baseline"])
        for c in conds:
            if c != "baseline":
                rate = sum(r["success"] for r in by[c]) / len(by[c])
                print(f"success ratio {c} / baseline: {rate / base:.2f}" if base else
                      f"success ratio {c} / baseline: baseline had no success")
    for r in results:
        if r["duplicate_runs"]:
            print(f"DUPLICATE RUNS in {r['cond']} seed {r['seed']}: {r['duplicate_runs']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

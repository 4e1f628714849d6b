"""Bench: the single-object planner's results and CPU time, to compare two checkouts bit for bit.

    PYTHONPATH=CHECKOUT .venv/bin/python bench/plan_identity.py dump OUT.json [--seeds 1 2 3 4]
    PYTHONPATH=CHECKOUT .venv/bin/python bench/plan_identity.py time [--repeat 5]

`dump` writes, per scenario and seed, the first plan's JSON (timings removed), a digest of every
tree array, and the plans of replans from perturbed object poses (reusing the tree, growing a fresh
one, and from a pose too far off for reuse), so two checkouts can be diffed. `time` prints the
median CPU time (time.process_time: all threads) of the first plan and of a fresh-tree replan of
paper_fig3_9, seed 1.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import statistics
import sys
import time
from pathlib import Path

# bench/ holds other benchmarks named like our packages: keep it off the import path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from groundstation.planning.planner import Planner, SinglePlan  # noqa: E402
from groundstation.planning.rrt import Tree  # noqa: E402
from groundstation.scenario import load_scenario  # noqa: E402

SCENARIOS = ("paper_fig3_9", "paper_obstacle", "paper_table3_1")
TREE_ARRAYS = ("state", "parent", "action", "phi", "param", "depth", "family", "robot_start", "robot_end",
               "approach", "time", "acc", "risk", "particles", "weights")
# object offsets (dx, dy, dtheta) from the first step's start: within reuse radius, and beyond it
OFFSETS = ((0.02, -0.01, 0.05), (0.15, 0.10, 0.3), (-0.3, 0.2, -1.0))


def plan_json(plan: SinglePlan) -> dict:
    """The plan without its wall-clock timing (the only field that may differ between runs)."""
    d = plan.to_json()
    d.pop("planning_time_s", None)
    return d


def tree_digest(tree: Tree) -> dict[str, str]:
    """sha256 of each tree array's first `n` rows: equal digests mean a bit-identical tree."""
    n = tree.n
    return {k: hashlib.sha256(np.ascontiguousarray(getattr(tree, k)[:n]).tobytes()).hexdigest()[:16]
            for k in TREE_ARRAYS} | {"n": n, "samples": tree.samples_drawn}


def replans(planner: Planner) -> list[dict]:
    """Replans from object poses near and far from the plan's steps, with tree reuse and fresh trees."""
    out = []
    first = planner.current
    steps = first.steps or ()
    for k, step in enumerate(steps[:2]):
        for off in OFFSETS:
            for fresh in (False, True):
                planner.reset()
                planner._last_replan_at = None
                obs = np.array(step.object_before) + np.array(off)
                robot = np.array(step.robot_end_pose) + np.array([0.05, -0.05, 0.1])
                planner._replan(obs, robot, fresh=fresh)
                out.append({"step": k, "offset": off, "fresh": fresh, "plan": plan_json(planner.current),
                            "tree": tree_digest(planner.tree)})
    return out


def dump(path: str, seeds: list[int]) -> None:
    res = {}
    for name in SCENARIOS:
        sc = load_scenario(name)
        for seed in seeds:
            planner = Planner(sc, seed=seed, replan_nodes=3000)
            plan = planner.plan()
            res[f"{name}/{seed}"] = {"plan": plan_json(plan), "tree": tree_digest(planner.tree),
                                     "replans": replans(planner)}
            print(f"{name} seed {seed}: {len(plan.steps)} steps, {len(res[f'{name}/{seed}']['replans'])} replans",
                  file=sys.stderr)
    Path(path).write_text(json.dumps(res, indent=1, sort_keys=True))


def timing(repeat: int) -> None:
    sc = load_scenario("paper_fig3_9")
    first, again = [], []
    for _ in range(repeat):
        planner = Planner(sc, seed=1)
        c0 = time.process_time()
        plan = planner.plan()
        first.append(time.process_time() - c0)
        step = plan.steps[0]
        obs = np.array(step.object_before) + np.array(OFFSETS[1])
        c0 = time.process_time()
        planner._replan(obs, np.array(step.robot_end_pose), fresh=True)
        again.append(time.process_time() - c0)
    print(f"first plan CPU median {statistics.median(first):.3f} s  {[round(v, 3) for v in first]}")
    print(f"fresh replan CPU median {statistics.median(again):.3f} s  {[round(v, 3) for v in again]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump")
    d.add_argument("out")
    d.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4])
    t = sub.add_parser("time")
    t.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    if a.cmd == "dump":
        dump(a.out, a.seeds)
    else:
        timing(a.repeat)


if __name__ == "__main__":
    main()

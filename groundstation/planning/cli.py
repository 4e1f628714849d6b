"""`tailbot plan single SCENARIO [--json] [--seed N] [--nodes N] [--plot PNG]`."""

from __future__ import annotations

import argparse
import json
import sys

from groundstation import cli_args as ca
from groundstation.errors import BadInput
from groundstation.scenario import VARIANTS, load_scenario


def register(psub: argparse._SubParsersAction) -> None:
    p = psub.add_parser("single", help="plan a single-object task with the particle RRT (Kim 2017, ch. 3)",
                        description="Build a particle RRT over the scenario's primitives and print the best plan.")
    p.add_argument("scenario", metavar="SCENARIO", help="scenario TOML path or shipped scenario name")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.add_argument("--seed", type=ca.seed, default=None, help="random seed (default: the scenario's)")
    p.add_argument("--nodes", type=ca.int_range(2), default=None, help="tree nodes (default: planner.nodes)")
    p.add_argument("--particles", type=ca.positive_int, default=None, help="particles per node (default: planner.particles)")
    p.add_argument("--variant", choices=VARIANTS, default=None, help="planner variant (default: planner.variant)")
    p.add_argument("--preferences", default=None, metavar="time=A,safety=C",
                   help="preference vector alpha: two of time/accuracy/safety, the third is 1 - the others "
                        "(three must sum to 1; default: the scenario's planner.preferences)")
    p.add_argument("--plot", metavar="PNG", type=ca.image_file, default=None, help="write a plot of tree, object and robot paths")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from groundstation.planning.planner import Planner

    if args.nodes is not None and args.nodes < 2:
        raise BadInput(f"--nodes must be >= 2, got {args.nodes}")
    if args.particles is not None and args.particles < 1:
        raise BadInput(f"--particles must be >= 1, got {args.particles}")
    scenario = load_scenario(args.scenario)
    if getattr(args, "preferences", None) is not None:
        from groundstation.task_setup import parse_preferences, with_planner

        scenario = with_planner(scenario, preferences=parse_preferences(args.preferences))
    planner = Planner(scenario, seed=args.seed, nodes=args.nodes, particles=args.particles, variant=args.variant)
    print(f"planning {scenario.name}: {planner.s.cfg.nodes} nodes x {planner.s.cfg.particles} particles ...",
          file=sys.stderr)
    plan = planner.plan()
    if args.plot:
        from groundstation.planning.plot import plot_plan

        plot_plan(plan, planner.tree, scenario, args.plot)
        print(f"plot written to {args.plot}", file=sys.stderr)
    if args.json:
        print(json.dumps(plan.to_json()))
    else:
        c = plan.costs
        print(f"{len(plan.steps)} primitives, predicted final {tuple(round(v, 3) for v in plan.predicted_final)}")
        for i, s in enumerate(plan.steps, 1):
            print(f"  {i:2d}. {s.name:<11} phi={s.phi:6.3f} {s.rotation} -> "
                  f"({s.object_after[0]:6.3f}, {s.object_after[1]:6.3f}, {s.object_after[2]:5.2f})  {s.duration:5.1f} s"
                  f"  risk {s.cost_safety:.2f}")
        print(f"costs: time {c.time:.1f} s, accuracy {c.accuracy:.3f}, safety (collision probability) {c.safety:.3f}, "
              f"total {c.total:.3f}; "
              f"Pr(goal) {c.goal_probability:.2f}; tree {plan.tree_nodes} nodes in {plan.planning_time_s:.2f} s")
    return 0

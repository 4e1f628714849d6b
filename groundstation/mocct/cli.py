"""`tailbot plan multi SCENARIO`: MOCCT plan as text or JSON (CONTRACTS.md), optional PNG."""

from __future__ import annotations

import argparse
import json
import sys

from groundstation.errors import BadInput
from groundstation.mocct.model import MODES
from groundstation.mocct.plan import ALGOS, MultiPlan, plan_multi
from groundstation.mocct.search import SearchLimit


def register(psub: argparse._SubParsersAction) -> None:
    p = psub.add_parser(
        "multi",
        help="multi-object collection via cooperative towing (MOCCT)",
        description="Plan which robots (solo or conjoined pairs) tow which bundles to which goals so the "
        "scenario's goal formula holds. Costs are Euclidean path lengths (m).",
    )
    p.add_argument("scenario", help="scenario TOML path or shipped name (e.g. paper_fig4_6)")
    p.add_argument("--algo", choices=ALGOS, default="basic",
                   help="exact (uniform cost), basic (A*, optimal), ons (greedy skimming), "
                        "anytime (ONS then bounded branch and bound); default basic")
    p.add_argument("--mode", choices=MODES, default=None, help="robot roles; default: the scenario's task.mode")
    p.add_argument("--time-limit", type=float, default=None, metavar="S", help="planning budget in seconds")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.add_argument("--plot", metavar="PNG", default=None, help="draw the plan as a graph over the arena")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.time_limit is not None and args.time_limit <= 0:
        raise BadInput(f"--time-limit must be > 0 seconds, got {args.time_limit}")
    try:
        plan = plan_multi(args.scenario, algo=args.algo, mode=args.mode, time_limit=args.time_limit)
    except SearchLimit as exc:
        print(f"tailbot: planning stopped: {exc}; raise --time-limit or use --algo ons/anytime", file=sys.stderr)
        return 1
    if args.plot:
        from groundstation.mocct.plot import plot_plan
        from groundstation.scenario import load_scenario

        plot_plan(plan, load_scenario(args.scenario), args.plot)
        print(f"plot written to {args.plot}", file=sys.stderr)
    if args.json:
        json.dump(plan.to_json(), sys.stdout)
        sys.stdout.write("\n")
    else:
        print(describe(plan))
    return 0


def describe(plan: MultiPlan) -> str:
    lines = [f"{plan.algo} / {plan.mode}: cost {plan.cost:.3f} m ({plan.combine}), {len(plan.steps)} steps, "
             f"{plan.expanded_states} states expanded, {plan.planning_time_s:.3f} s, satisfied={plan.satisfied}"]
    if plan.lower_bound is not None and not plan.optimal:
        lines.append(f"  lower bound {plan.lower_bound:.3f} m (gap {plan.cost - plan.lower_bound:.3f} m)")
    for k, (step, c) in enumerate(zip(plan.steps, plan.step_costs, strict=True), 1):
        lines.append(f"step {k} (cost {c:.3f}):")
        for a in step:
            objs = f" [{', '.join(a.objects)}]" if a.objects else ""
            lines.append(f"  {'+'.join(a.robots):8s} {a.op:8s} {a.from_site} -> {a.to_site}{objs}")
    lines.append("final: " + ", ".join(f"{o}@{s}" for o, s in plan.final_sites.items()))
    return "\n".join(lines)

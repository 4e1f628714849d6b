"""`tailbot plan multi SCENARIO`: MOCCT plan as text or JSON (CONTRACTS.md), optional PNG."""

from __future__ import annotations

import argparse
import json
import sys
import time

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
    p.add_argument("--time-limit", type=float, default=None, metavar="S",
                   help="planning budget in seconds: ons/anytime return the best plan found by then, "
                        "exact/basic exit 1 if the optimum is not reached (default: unbounded; anytime 10 s)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.add_argument("--plot", metavar="PNG", default=None, help="draw the plan as a graph over the arena")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.time_limit is not None and args.time_limit <= 0:
        raise BadInput(f"--time-limit must be > 0 seconds, got {args.time_limit}")
    progress = None if args.quiet else Progress()
    try:
        plan = plan_multi(args.scenario, algo=args.algo, mode=args.mode, time_limit=args.time_limit,
                          progress=progress)
    except SearchLimit as exc:
        bound = f" (optimal cost >= {exc.bound:.3f} m)" if exc.bound > 0 else ""
        hint = "raise --time-limit" if args.algo in ("ons", "anytime") else "raise --time-limit or use --algo ons/anytime"
        print(f"tailbot: planning stopped, no plan yet: {exc}{bound}; {hint}", file=sys.stderr)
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


class Progress:
    """Progress lines on stderr once planning has run for a second (then at most one a second) — why:
    a long search should say it is alive and how good the best plan and the bound are."""

    def __init__(self, after: float = 1.0, every: float = 1.0, stream=None):
        self.t0 = time.perf_counter()
        self.after, self.every = after, every
        self.stream = stream if stream is not None else sys.stderr
        self.last = -1.0

    def __call__(self, phase: str, expanded: int, best: float | None, bound: float | None) -> None:
        now = time.perf_counter() - self.t0
        if now < self.after or now - self.last < self.every:
            return
        self.last = now
        best_s = f"{best:.3f} m" if best is not None else "none yet"
        bound_s = f"{bound:.3f} m" if bound is not None else "-"
        print(f"tailbot: planning {phase}: {expanded} states expanded, best plan {best_s}, bound {bound_s}, "
              f"{now:.0f} s", file=self.stream, flush=True)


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

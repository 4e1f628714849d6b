"""`tailbot scenarios`: list the shipped scenarios, or validate a file with the checks every command runs
(docs/scenario.md), so "valid" means `plan`, `sim`, `run` and `track` accept it."""

from __future__ import annotations

import argparse
import json

from groundstation.scenario import builtin_scenarios, load_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenarios", help="list the shipped scenarios or validate a scenario file")
    p.add_argument("scenario", nargs="?", help="a scenario file or shipped name to validate")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.scenario is None:
        names = builtin_scenarios()
        print(json.dumps(names) if args.json else "\n".join(names))
        return 0
    sc = load_scenario(args.scenario)
    info = {"name": sc.name, "task": sc.task.kind, "robots": [r.id for r in sc.robots],
            "objects": [o.id for o in sc.objects], "goals": [g.id for g in sc.goals], "valid": True}
    print(json.dumps(info) if args.json else f"{sc.name}: valid ({sc.task.kind}, {len(sc.robots)} robots, "
          f"{len(sc.objects)} objects, {len(sc.goals)} goals)")
    return 0

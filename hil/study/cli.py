"""`tailbot study NAME|FILE [--trials N] [--jobs N | --scheduler URL] [--out DIR] [--camera]`.

The study's kind picks the reduction: sim (final poses, time/error bars), primitive (Table 3.1's
displacements), plan_multi (planning time, states, cost against exact)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from groundstation.errors import BadInput


def register(sub: argparse._SubParsersAction) -> None:
    from hil.study.spec import shipped

    p = sub.add_parser("study", help="a matrix of seeded HIL trials with the dissertation's statistics",
                       description="Run a study (shipped: " + ", ".join(shipped()) + "; or a study TOML file): "
                       "every cell x trial as a seeded `tailbot sim` run, resumable, in parallel; writes "
                       "trials.jsonl, summary.json, summary.md and plots to --out.")
    p.add_argument("study", help="shipped study name or study file")
    p.add_argument("--trials", type=int, default=None, help="trials per cell (default: the study's)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1; 0 = all cores)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help="run trials on a dask scheduler")
    p.add_argument("--out", default=None, help="output folder (default studies/NAME; an existing one is resumed)")
    p.add_argument("--camera", action="store_true", default=None,
                   help="render frames and track tags in every trial (default: the study's, usually physics poses)")
    p.add_argument("--python", default="micropython", choices=("micropython", "cpython"))
    p.add_argument("--json", action="store_true", help="print the per-cell summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from groundstation.scenario import load_scenario
    from hil.study.engine import run_study, with_trials
    from hil.study.plots import final_poses, time_error_bars
    from hil.study.spec import load_study
    from hil.study.summary import markdown, summarise

    if args.trials is not None and args.trials < 1:
        raise BadInput(f"--trials must be >= 1, got {args.trials}")
    if args.jobs < 0:
        raise BadInput(f"--jobs must be >= 0 (0 = all cores), got {args.jobs}")
    if args.scheduler and args.jobs not in (0, 1):
        raise BadInput("--jobs and --scheduler exclude each other: the scheduler's workers run the trials")
    study = with_trials(load_study(args.study), args.trials)
    for cell in study.cells:            # every cell's scenario loads before any trial runs
        if cell.scenario:
            load_scenario(cell.scenario)
    out = Path(args.out or Path("studies") / study.name)
    records = run_study(study, out, jobs=args.jobs or None, scheduler=args.scheduler, camera=args.camera,
                        python=args.python, progress=sys.stderr)
    if study.kind == "primitive":
        from hil.study.plots import primitive_scatter
        from hil.study.summary_primitive import markdown_primitive, summarise_primitive

        cells = summarise_primitive(study, records)
        md = markdown_primitive(study, cells)
        primitive_scatter(out / "displacements.png", cells, records)
        failed = sum(1 for r in records if str(r.get("reason", "")).startswith("executor error"))
    elif study.kind == "plan_multi":
        from hil.study.plots import plan_times
        from hil.study.summary_plan import markdown_plan, summarise_plan

        cells = summarise_plan(study, records)
        md = markdown_plan(study, cells)
        plan_times(out / "plan_times.png", cells)
        failed = sum(c["failed_trials"] for c in cells)
    elif study.kind == "sim_multi":
        from hil.study.summary_multi import markdown_multi, summarise_multi

        cells = summarise_multi(study, records)
        md = markdown_multi(study, cells, records)
        failed = sum(c["failed_trials"] for c in cells)
    else:
        sc = load_scenario(study.scenario)
        goal = sc.goal(sc.task.goal)
        cells = summarise(study, records, goal.position)
        md = markdown(study, cells)
        final_poses(out / "final_poses.png", [c.label for c in study.cells], records, goal.position,
                    study.arrival_radius)
        time_error_bars(out / "time_error.png", cells)
        failed = sum(c["failed_trials"] for c in cells)
    (out / "summary.json").write_text(json.dumps({"study": study.name, "kind": study.kind, "cells": cells}, indent=1))
    (out / "summary.md").write_text(md)
    if args.json:
        print(json.dumps({"study": study.name, "out_dir": str(out), "cells": cells}))
    else:
        print((out / "summary.md").read_text())
        print(f"records, summary and plots in {out}", file=sys.stderr)
    return 0 if failed == 0 else 1

"""`tailbot calibrate primitives`: options, the choice of executor, and fit + write of the campaign's model.

Why apart from the run engine (runner.py): the engine is shared by `calibrate identify`, the
study and the benches; this is the one command's argparse and body.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from calibration.runner import (
    EXECUTORS,
    ExecutorOptions,
    RunExecutor,
    load_executor_plugins,
    run_campaign,
    run_file_for,
)
from groundstation.errors import BadInput


def register(sub: Any) -> None:
    """`tailbot calibrate primitives ...` (added to the calibrate command's list of sub-commands)."""
    p = sub.add_parser("primitives", help="learn a primitive's displacement model from N runs (Kim 2017 §3.3.4)",
                       description="Execute N independent runs of one motion primitive, fit the mean and "
                                   "covariance of the object displacement (cm, cm, rad) and of the robot end "
                                   "pose, and write them into a model file. Runs are resumable: finished runs "
                                   "are kept in MODEL.<primitive>.s<seed>.runs.jsonl beside --out.")
    p.add_argument("--primitive", required=True, help="primitive name: U0, U1, U2, ...")
    p.add_argument("--runs", type=int, default=20, help="number of runs (default 20, as in the dissertation)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--sim", nargs="?", const="", metavar="SCENARIO",
                     help="run in the simulated world (optional scenario name or path)")
    src.add_argument("--link", action="append", metavar="ID=URL", help="lab run: the car's MAVLink link")
    p.add_argument("--source", help="lab run: camera source for tracking")
    p.add_argument("--scenario", metavar="FILE",
                   help="lab run: scenario file (or shipped name) with the arena, floor tags, camera, the car "
                        "(its id is the --link ID) and the object to calibrate with")
    p.add_argument("--connect-timeout", type=float, default=None, metavar="S",
                   help="lab run: seconds to wait for the car's first heartbeat (default 15)")
    p.add_argument("--wait-timeout", type=float, default=None, metavar="S",
                   help="lab run: seconds to wait for the object to be put back in the working area (default 300)")
    p.add_argument("--record", metavar="DIR", help="lab run: write the session's run.tlog and events.jsonl to DIR "
                                                   "(a new or empty folder)")
    p.add_argument("--key-file", default=None,
                   help="lab run: MAVLink signing key (default ~/.config/tailbot/signing.key when it exists; "
                        "see `tailbot keys`)")
    p.add_argument("--no-sign", action="store_true", help="lab run: unsigned even when a key exists (not recommended)")
    p.add_argument("--no-camera", action="store_true",
                   help="hil executor: feed physics truth poses instead of the virtual camera + tracker")
    p.add_argument("--python", choices=("micropython", "cpython"), default=None,
                   help="hil executor: firmware interpreter (default micropython)")
    p.add_argument("--executor", help="executor: world (physics only, U1/U2), model (samples a model file), or "
                                      "one a plugin registers (hil, lab); default: hil if registered, else world "
                                      "with --sim; lab with --link")
    p.add_argument("--model", help="model executor: model file or shipped name to sample from (default paper)")
    p.add_argument("--out", required=True, metavar="MODEL.json", help="model file to write (created or updated)")
    p.add_argument("--base", default="paper",
                   help="model the new --out file starts from (its other primitives and parameters; default "
                        "paper); ignored when --out exists, which is then the base")
    p.add_argument("--merge", choices=("replace", "pool"), default="replace",
                   help="if --out already has this primitive: replace it (default) or pool the statistics")
    p.add_argument("--angles", choices=("unwrapped", "circular"), default="unwrapped",
                   help="angle statistics: unwrapped (default; continuous rotation as the executors report it) "
                        "or circular (external data known only modulo 2 pi); see calibration/README.md")
    p.add_argument("--shape", help="--sim: object shape (cylinder, square, triangle, star; default: the scenario's)")
    p.add_argument("--mass", type=float, metavar="GRAMS", help="--sim: object mass in grams (default: the scenario's)")
    p.add_argument("--mu", type=float, metavar="MU",
                   help="--sim: the object's floor friction (default: the scenario's objects[].mu, else "
                        "[hil.physics] mu_object; `tailbot calibrate identify` finds it from a lab measurement)")
    p.add_argument("--u0-d", type=float, nargs="+", metavar="CM",
                   help="U0 with the hil/lab executors: planned object travels d, cycled over the runs (default "
                        "6 10 14); the fit is the displacement per cm of d (calibration/README.md)")
    add_run_options(p)
    p.set_defaults(func=_cmd_primitives)


def add_run_options(p: Any) -> None:
    """--seed, --jobs, --scheduler, --json: how a command's runs are seeded and where they execute."""
    p.add_argument("--seed", type=int, default=1, help="base seed; run k uses SeedSequence([seed, k])")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on a dask.distributed scheduler")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")


def _choose_executor(args: Any) -> tuple[str, RunExecutor]:
    load_executor_plugins()
    name = args.executor
    if name is None:
        if args.link:
            name = "lab"
        elif "hil" in EXECUTORS:
            name = "hil"
        else:
            name = "world"
    if name == "lab" and "lab" not in EXECUTORS:
        raise BadInput("lab calibration runs need the fleet integration's 'lab' executor, which this build "
                       "does not register; use --sim or --executor model")
    if name == "lab" and not (args.link and args.source):
        raise BadInput("lab runs need both --link ID=URL and --source CAMERA")
    lab_scenario = getattr(args, "scenario", None)
    if lab_scenario is not None and args.sim is not None:
        raise BadInput("--scenario is the lab's arena file and --sim SCENARIO the simulated one; give only one")
    if name == "lab" and lab_scenario is None:
        raise BadInput("lab runs need --scenario FILE: the arena, floor tags, camera, car and object of the lab")
    factory = EXECUTORS.get(name)
    if factory is None:
        raise BadInput(f"unknown --executor {name!r}; registered: {', '.join(sorted(EXECUTORS))}")
    params: dict[str, Any] = {}
    if getattr(args, "shape", None) is not None:
        params["shape"] = args.shape
    if getattr(args, "mass", None) is not None:
        params["mass"] = args.mass
    if getattr(args, "mu", None) is not None:
        params["mu"] = args.mu
    if params and args.sim is None:
        raise BadInput("--shape, --mass and --mu choose the simulated object; add --sim (lab runs use the real "
                       "object)")
    hil_only = [f for f, v in (("--no-camera", getattr(args, "no_camera", False)),
                               ("--python", getattr(args, "python", None))) if v]
    if hil_only and name != "hil":
        raise BadInput(f"{' and '.join(hil_only)}: only for the hil executor (this campaign uses {name}); drop "
                       f"them or use --executor hil")
    lab_only = [f for f, v in (("--record", getattr(args, "record", None)),
                               ("--connect-timeout", getattr(args, "connect_timeout", None)),
                               ("--wait-timeout", getattr(args, "wait_timeout", None)),
                               ("--key-file", getattr(args, "key_file", None)),
                               ("--no-sign", getattr(args, "no_sign", False) or None)) if v is not None]
    if lab_only and name != "lab":
        raise BadInput(f"{' and '.join(lab_only)}: only for lab runs with --link (this campaign uses {name}); "
                       f"drop them")
    u0_d = getattr(args, "u0_d", None)
    if u0_d is not None:
        if args.primitive != "U0" or name not in ("hil", "lab"):
            raise BadInput(f"--u0-d sets U0's planned travels for the hil and lab executors (this campaign: "
                           f"{args.primitive} with {name}); drop it")
        if len(u0_d) < 2 or not all(math.isfinite(v) and v > 0 for v in u0_d) or len(set(u0_d)) < 2:
            raise BadInput(f"--u0-d {' '.join(map(str, u0_d))}: give at least two different positive travels in "
                           f"cm, e.g. --u0-d 6 10 14")
        params["u0_d_cm"] = tuple(u0_d)
    if getattr(args, "no_camera", False):
        params["camera"] = False
    if getattr(args, "python", None):
        params["python"] = args.python
    if getattr(args, "record", None):
        params["record"] = args.record
    if name == "lab":
        params["signing"] = {"key_file": getattr(args, "key_file", None), "no_sign": bool(getattr(args, "no_sign", False))}
    for key in ("connect_timeout", "wait_timeout"):
        v = getattr(args, key, None)
        if v is not None:
            if not (math.isfinite(v) and v > 0):
                raise BadInput(f"--{key.replace('_', '-')} must be a positive number of seconds, got {v}")
            params["object_timeout" if key == "wait_timeout" else key] = v
    opts = ExecutorOptions(primitive=args.primitive, scenario=args.sim or lab_scenario or None,
                           links=tuple(args.link or ()),
                           source=args.source, model=args.model, params=params)
    return name, factory(opts)


def _model_rotation(model: str, primitive: str) -> str:
    """The rotation sense the model file states for the primitive (default cw, the dissertation's)."""
    from groundstation.planning.model_file import read_model_file

    p = read_model_file(model).primitives.get(primitive)
    return str(p.extra.get("rotation", "cw")) if p is not None else "cw"


def _cmd_primitives(args: Any) -> int:
    from calibration.fit import fit_primitive
    from calibration.model_merge import merge_models, save_model, today
    from groundstation.planning.model_file import ModelFile, read_model_file

    if args.jobs is not None and args.jobs < 1:
        raise BadInput(f"--jobs is {args.jobs}; it must be at least 1")
    out = Path(args.out)
    name, executor = _choose_executor(args)
    rf = run_file_for(out, args.primitive, args.seed)
    try:
        res = run_campaign(executor, args.runs, rf, primitive=args.primitive, base_seed=args.seed,
                           executor_name=name, jobs=args.jobs, scheduler=args.scheduler, progress=sys.stderr,
                           object_override={k: v for k, v in (("shape", getattr(args, "shape", None)),
                                                              ("mass_g", getattr(args, "mass", None)),
                                                              ("mu", getattr(args, "mu", None)))
                                            if v is not None})
    finally:
        close = getattr(executor, "close", None)      # the lab executor's live link and camera
        if callable(close):
            close()
    rotation = getattr(executor, "rotation", None) or _model_rotation(args.model or args.base or "paper", args.primitive)
    what = "".join(f", {k} {v}" for k, v in (("scenario", args.sim or None), ("shape", getattr(args, "shape", None)),
                                               ("mass g", getattr(args, "mass", None)),
                                               ("mu", getattr(args, "mu", None))) if v is not None)
    fit = fit_primitive(args.primitive, res.records, angles=args.angles, rotation=rotation,
                        source=f"tailbot calibrate primitives ({name}, {args.runs} runs, seed {args.seed}{what})")
    run_id = {"run_file": rf.name, "base_seed": args.seed}
    model_entry = dataclasses.replace(fit.model, extra={**fit.model.extra, **run_id})
    new = ModelFile(primitives={args.primitive: model_entry}, source=model_entry.source or "", created=today())
    if out.exists() or args.base:
        old = read_model_file(out if out.exists() else args.base)
        prev = old.primitives.get(args.primitive)
        if args.merge == "pool" and prev is not None and all(prev.extra.get(k) == v for k, v in run_id.items()):
            raise BadInput(f"{out}: {args.primitive} already holds the runs of {rf.name} (seed {args.seed}); "
                           f"pooling them again would count them twice: use another --seed or --merge replace")
        new = merge_models(old, new, mode=args.merge)
    save_model(new, out)
    g = fit.model.displacement
    result = {"primitive": args.primitive, "runs": args.runs, "executed": res.executed, "resumed": res.resumed,
              "used": fit.used, "rejected": fit.rejected, "rejected_reasons": fit.rejected_reasons,
              "mean": g.mean.tolist() if g is not None else None, "cov": g.cov.tolist() if g is not None else None,
              "L_min": fit.model.l_min, "L_min_var": fit.model.l_min_var, "out": str(out), "run_file": str(rf),
              "wall_time_s": round(res.wall_time_s, 3)}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{args.primitive}: {fit.used} runs used, {fit.rejected} rejected {fit.rejected_reasons or ''}")
        if g is not None:
            print("  mean " + np.array2string(g.mean, precision=4))
            print("  cov  " + np.array2string(g.cov, precision=4).replace("\n", "\n       "))
        if fit.model.l_min is not None:
            print(f"  L_min {fit.model.l_min:.3f} cm (var {fit.model.l_min_var:.4f} cm^2)")
        print(f"  written to {out} (runs in {rf})")
    return 0

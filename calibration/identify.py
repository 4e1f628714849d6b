"""`tailbot calibrate identify`: find the simulator parameter that reproduces a measured primitive.

Why: a lab knows its objects' shape and mass but rarely their floor friction, and the HIL can only
predict what a primitive does with an object whose friction it has.  Measure one primitive in the lab
(e.g. U1's mean x from `tailbot calibrate primitives --link ...`), then let this tool find the value of
one unknown parameter (the object's floor μ, its mass, or any `[hil.physics]` number) at which the
simulated campaign's mean matches it.  Everything else the HIL then predicts for that object (other
primitives, other shapes of the same material) is a prediction, not a fit (calibration/README.md,
"Shape study").

Method: the campaign mean as a function of the parameter is root-found with Brent's method
(`scipy.optimize.brentq`) between the ends of `--range`; every evaluation reuses the same run seeds
(common random numbers), so the mean is a repeatable function of the parameter and differences
between evaluations are the parameter's effect, not noise.  A target outside what the range gives
is refused with the range's two means, so the operator can widen it or check the measurement.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np

from calibration.fit import RunRecord
from calibration.primitives_cli import add_run_options
from calibration.runner import (
    EXECUTORS,
    ExecutorOptions,
    RunExecutor,
    execute_runs,
    load_executor_plugins,
    run_seed,
)
from groundstation.errors import BadInput

COMPONENTS = ("x", "y", "dist")            # cm in the primitive frame; dist = hypot(x, y)
OBJECT_PARAMS = {"mu": "the object's floor friction μ_o", "mass": "the object's mass in grams"}
PHYSICS_PREFIX = "physics."
MIN_GOOD_RUNS = 2


@dataclass(frozen=True)
class Evaluation:
    """One campaign at one parameter value: mean displacement (cm, cm, rad ccw) of the good runs."""

    value: float
    mean: tuple[float, float, float] | None
    sd: tuple[float, float, float] | None
    used: int
    rejected: int

    def component(self, name: str) -> float:
        if self.mean is None:
            raise ValueError("no good runs")
        if name == "dist":
            return math.hypot(self.mean[0], self.mean[1])
        return self.mean[COMPONENTS.index(name)]


@dataclass(frozen=True)
class Identification:
    param: str
    component: str
    target: float
    value: float                    # the identified parameter value
    achieved: Evaluation            # the campaign at that value
    evaluations: tuple[Evaluation, ...]


def evaluate(executor: RunExecutor, value: float, runs: int, seed: int, *, jobs: int | None = 1,
             scheduler: str | None = None) -> Evaluation:
    """Run `runs` runs (seeds SeedSequence([seed, k]), the same at every value) and average the good ones."""
    todo = [(k, run_seed(seed, k)) for k in range(runs)]
    recs: list[RunRecord] = list(execute_runs(executor, todo, jobs=jobs, scheduler=scheduler))
    good = np.array([r.displacement for r in recs if r.ok and r.displacement is not None], float)
    used = len(good)
    if used < MIN_GOOD_RUNS:
        return Evaluation(value, None, None, used, len(recs) - used)
    m, s = good.mean(0), good.std(0, ddof=1)
    return Evaluation(value, tuple(map(float, m)), tuple(map(float, s)), used, len(recs) - used)


def identify(make_executor: Callable[[float], RunExecutor], *, param: str, component: str, target: float,
             lo: float, hi: float, runs: int, seed: int = 1, jobs: int | None = 1, scheduler: str | None = None,
             xtol: float | None = None, progress: TextIO | None = None) -> Identification:
    """The value in [lo, hi] at which the campaign mean's `component` equals `target` (Brent's method)."""
    from scipy.optimize import brentq

    if component not in COMPONENTS:
        raise BadInput(f"--target {component}=...: the component must be one of {', '.join(COMPONENTS)} (cm)")
    if not (math.isfinite(target)):
        raise BadInput(f"--target {component}={target}: give a finite number of cm")
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise BadInput(f"--range {lo} {hi}: give two finite numbers LO < HI")
    if runs < MIN_GOOD_RUNS:
        raise BadInput(f"--runs {runs}: each evaluation needs at least {MIN_GOOD_RUNS} runs (8 is a good start)")
    seen: dict[float, Evaluation] = {}

    def f(v: float) -> float:
        if v not in seen:
            ev = evaluate(make_executor(v), v, runs, seed, jobs=jobs, scheduler=scheduler)
            seen[v] = ev
            if progress is not None:
                got = "no good runs" if ev.mean is None else f"{component} {ev.component(component):.2f} cm"
                progress.write(f"identify {param} = {v:.6g}: {got} ({ev.used} used, {ev.rejected} rejected)\n")
                progress.flush()
            if ev.mean is None:
                raise BadInput(f"{param} = {v:.6g}: fewer than {MIN_GOOD_RUNS} of {runs} runs succeeded "
                               f"({ev.rejected} rejected); narrow --range to values the primitive works at")
        return seen[v].component(component) - target

    f_lo, f_hi = f(lo), f(hi)
    if f_lo == 0 or f_hi == 0:
        root = lo if f_lo == 0 else hi
    else:
        if (f_lo > 0) == (f_hi > 0):
            raise BadInput(f"target {component} = {target:g} cm is outside what {param} in [{lo:g}, {hi:g}] gives "
                           f"({f_lo + target:.2f} to {f_hi + target:.2f} cm); widen --range or check the "
                           f"measurement and the simulated object (--shape, --mass)")
        root = float(brentq(f, lo, hi, xtol=xtol if xtol is not None else (hi - lo) / 500, maxiter=40))
        f(root)
    evs = tuple(sorted(seen.values(), key=lambda e: e.value))
    return Identification(param, component, target, root, seen[root], evs)


# ------------------------------------------------------------------------------------------ CLI


def register(sub: Any) -> None:
    p = sub.add_parser("identify", help="find the HIL parameter (object μ, mass, a physics constant) that "
                                        "reproduces a measured primitive mean",
                       description="Root-find one simulator parameter so that a simulated calibration campaign "
                                   "of --primitive has the measured mean (--target). Typical use: the lab measured "
                                   "U1's mean drag x with its own object; identify that object's floor friction "
                                   "(--param mu), then simulate with --mu / objects[].mu.")
    p.add_argument("--primitive", required=True, help="primitive the measurement is of (U1, U2)")
    p.add_argument("--param", required=True, metavar="NAME",
                   help="mu (object floor friction), mass (object grams) or physics.NAME (an [hil.physics] "
                        "constant, world executor)")
    p.add_argument("--target", required=True, metavar="COMPONENT=CM",
                   help="the measured mean: x=38.8, y=2.1 or dist=39.0 (cm, primitive frame)")
    p.add_argument("--range", nargs=2, type=float, required=True, metavar=("LO", "HI"),
                   help="interval to search; the target must lie between the means at its ends")
    p.add_argument("--sim", nargs="?", const="", default="", metavar="SCENARIO",
                   help="scenario whose first robot and object are simulated (default: the default scenario)")
    p.add_argument("--executor", default="world", help="world (physics only, default) or hil (the full loop)")
    p.add_argument("--model", help="model file whose recipes (geometry, speeds) are driven (default paper)")
    p.add_argument("--shape", help="object shape for every evaluation (default: the scenario's)")
    p.add_argument("--mass", type=float, metavar="GRAMS", help="object mass in grams (unless --param mass)")
    p.add_argument("--mu", type=float, help="object floor friction (unless --param mu)")
    p.add_argument("--runs", type=int, default=8, help="runs per evaluation (default 8, same seeds each time)")
    p.add_argument("--xtol", type=float, default=None, help="parameter tolerance (default range / 500)")
    add_run_options(p)
    p.set_defaults(func=_cmd_identify)


def _parse_target(text: str) -> tuple[str, float]:
    if "=" not in text:
        raise BadInput(f"--target {text!r}: use COMPONENT=CM, e.g. --target x=38.8")
    name, _, val = text.partition("=")
    try:
        v = float(val)
    except ValueError:
        raise BadInput(f"--target {text!r}: {val!r} is not a number of cm") from None
    return name.strip(), v


def executor_maker(executor: str, primitive: str, param: str, *, scenario: str | None, model: str | None,
                   fixed: dict[str, Any]) -> Callable[[float], RunExecutor]:
    """value -> the executor of one evaluation, built by the registered factory (checked once here)."""
    load_executor_plugins()
    factory = EXECUTORS.get(executor)
    if factory is None or executor == "lab":
        raise BadInput(f"--executor {executor!r}: identify simulates; use world or hil "
                       f"(registered: {', '.join(sorted(EXECUTORS))})")
    if param.startswith(PHYSICS_PREFIX):
        if executor != "world":
            raise BadInput(f"--param {param}: physics constants are identified with --executor world")
        name = param[len(PHYSICS_PREFIX):]

        def params(v: float) -> dict[str, Any]:
            return {**fixed, "physics": {name: v}}
    elif param in OBJECT_PARAMS:
        if param in fixed:
            raise BadInput(f"--{param} fixes the parameter being identified; drop it")

        def params(v: float) -> dict[str, Any]:
            return {**fixed, param: v}
    else:
        raise BadInput(f"--param {param!r}: use mu, mass or physics.NAME")

    def make(v: float) -> RunExecutor:
        return factory(ExecutorOptions(primitive=primitive, scenario=scenario or None, model=model,
                                       params=params(v)))
    return make


def _cmd_identify(args: Any) -> int:
    import json

    component, target = _parse_target(args.target)
    if args.jobs is not None and args.jobs < 1:
        raise BadInput(f"--jobs is {args.jobs}; it must be at least 1")
    fixed = {k: v for k, v in (("shape", args.shape), ("mass", args.mass), ("mu", args.mu)) if v is not None}
    make = executor_maker(args.executor, args.primitive, args.param, scenario=args.sim, model=args.model,
                          fixed=fixed)
    lo, hi = args.range
    make(lo)                                     # bad scenario/shape/parameter names fail before any run
    res = identify(make, param=args.param, component=component, target=target, lo=lo, hi=hi, runs=args.runs,
                   seed=args.seed, jobs=args.jobs, scheduler=args.scheduler, xtol=args.xtol,
                   progress=None if args.json else sys.stderr)
    a = res.achieved
    if args.json:
        print(json.dumps({"param": res.param, "value": res.value, "component": component, "target": target,
                          "achieved_mean": a.mean, "achieved_sd": a.sd, "used": a.used, "rejected": a.rejected,
                          "evaluations": [{"value": e.value, "mean": e.mean, "used": e.used} for e in
                                          res.evaluations]}))
        return 0
    print(f"{args.primitive}: {res.param} = {res.value:.4g} gives {component} {a.component(component):.2f} cm "
          f"(target {target:g}); mean (x, y, θ ccw) = ({a.mean[0]:.1f} cm, {a.mean[1]:.1f} cm, {a.mean[2]:.2f} rad)"
          f" ± ({a.sd[0]:.1f}, {a.sd[1]:.1f}, {a.sd[2]:.2f}), {a.used} runs, {len(res.evaluations)} evaluations")
    if res.param in OBJECT_PARAMS:
        print(f"  use it: --{res.param} {res.value:.4g} with --sim, or `{res.param} = "
              f"{res.value / 1000 if res.param == 'mass' else res.value:.4g}` in the scenario's [[objects]]")
    else:
        print(f"  use it: [hil.physics] {res.param[len(PHYSICS_PREFIX):]} = {res.value:.4g}")
    return 0

"""Simulator fidelity table: U1/U2 calibrated on the physics vs Kim 2017 (not a test).

Runs the `world` executor (hil.world physics, the planner-compiled recipes, the firmware's executor)
for the dissertation's two studies and prints ours vs the paper, mean ± σ, the x ratio and the
rotation difference (continuous and modulo 2π), with the must-show verdicts:
- §3.3.4 (scenario paper_fig3_9's 30 g cylinder): x within 20 %, θ within 0.5 rad (modulo 2π),
- Table 3.1 (23 g triangle, square, star, cylinder, same 7.5 cm size): x within 20 %.
θ is in the model-file convention (sense · measured rotation, "cw": calibration/README.md).

The dissertation does not give the 23 g objects' floor friction, and mass alone cannot explain their
longer drags (calibration/README.md, "Shape study"). So the shapes study first identifies it from ONE
cell, the cylinder's U1 x = 38.8 cm (`calibration.identify`, Brent's method, 8 runs per evaluation),
and then predicts the other seven cells with that μ (`--shapes-mu` skips the identification).

    .venv/bin/python bench/fidelity.py [--runs 20] [--seed 1] [--jobs 2] [--study main|shapes|all]
                                       [--physics KEY=VALUE ...] [--model paper|FILE] [--shapes-mu MU]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from calibration.identify import executor_maker, identify  # noqa: E402
from calibration.runner import run_seed  # noqa: E402
from groundstation.planning.models import load_model  # noqa: E402
from groundstation.scenario import load_scenario  # noqa: E402
from hil.calibration_world import WorldExecutor  # noqa: E402
from hil.params import PhysicsParams  # noqa: E402

# Kim 2017 Table 3.1 (chain 35 g / 70 cm, objects 23 ± 2 g): mean and σ of (x cm, y cm, θ rad "cw")
TABLE_3_1 = {
    ("U1", "triangle"): ((41.1, -1.2, 6.6), (3.1, 2.5, 0.6)),
    ("U1", "square"): ((41.5, 1.8, 6.4), (3.0, 2.5, 0.5)),
    ("U1", "star"): ((44.4, 1.2, 7.0), (2.7, 2.8, 0.5)),
    ("U1", "cylinder"): ((38.8, 2.1, 6.5), (3.3, 2.2, 0.6)),
    ("U2", "triangle"): ((84.5, -23.8, 4.5), (10.7, 12.7, 0.9)),
    ("U2", "square"): ((90.9, -47.2, 4.2), (6.5, 11.5, 0.6)),
    ("U2", "star"): ((99.1, -28.2, 4.3), (7.4, 13.2, 0.9)),
    ("U2", "cylinder"): ((92.0, -23.9, 3.6), (11.3, 18.9, 1.0)),
}
SHAPES = ("triangle", "square", "star", "cylinder")


@dataclass(frozen=True)
class Cell:
    """One campaign: primitive, object shape/mass (None: the scenario's), and the paper's numbers."""

    study: str
    primitive: str
    shape: str | None
    mass_g: float | None
    paper_mean: tuple[float, float, float]
    paper_sd: tuple[float, float, float]
    mu: float | None = None            # object floor friction (None: the physics default μ_o)


def _job(args: tuple) -> tuple[bool, tuple[float, float, float] | None, str]:
    cell, physics, model, k, seed = args
    sc = load_scenario("paper_fig3_9")
    obj = sc.objects[0]
    if cell.shape is not None:
        obj = replace(obj, shape=cell.shape)
    if cell.mass_g is not None:
        obj = replace(obj, mass=cell.mass_g / 1000.0)
    if cell.mu is not None:
        obj = replace(obj, mu=cell.mu)
    ex = WorldExecutor(cell.primitive, sc.robots[0], obj, physics, model=model, rotation="cw")
    r = ex(k, run_seed(seed, k))
    return r.ok, r.displacement, r.reason


def cells(study: str, model: str, shapes_mu: float | None = None) -> list[Cell]:
    out: list[Cell] = []
    if study in ("main", "all"):
        m = load_model(model)
        for prim in ("U1", "U2"):
            p = m.primitive(prim)
            mean = (p.mean[0] * 100, p.mean[1] * 100, float(p.measured_sense * p.mean[2]))
            sd = tuple(float(math.sqrt(max(v, 0.0))) for v in np.diag(p.cov))
            out.append(Cell("§3.3.4", prim, None, None, mean, (sd[0] * 100, sd[1] * 100, sd[2])))
    if study in ("shapes", "all"):
        for prim in ("U1", "U2"):
            for shape in SHAPES:
                mean, sd = TABLE_3_1[(prim, shape)]
                out.append(Cell("Table 3.1", prim, shape, 23.0, mean, sd, shapes_mu))
    return out


def _parse_physics(items: list[str]) -> PhysicsParams:
    table: dict[str, float] = {}
    for kv in items:
        if "=" not in kv:
            raise SystemExit(f"--physics {kv!r}: use KEY=VALUE, e.g. object_shell=0.3")
        k, v = kv.split("=", 1)
        table[k] = float(v)
    return PhysicsParams.from_table(table or None)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--study", choices=("main", "shapes", "all"), default="all")
    ap.add_argument("--physics", nargs="*", default=[], help="PhysicsParams overrides KEY=VALUE (default: none)")
    ap.add_argument("--model", default="paper", help="model file whose recipes (geometry, speeds) are driven")
    ap.add_argument("--shapes-mu", type=float, default=None,
                    help="floor μ of Table 3.1's 23 g objects (default: identified from the U1 cylinder cell)")
    a = ap.parse_args()
    physics = _parse_physics(a.physics)
    print(f"fidelity: world executor, {a.runs} runs per cell, seed {a.seed}, {a.jobs} jobs, model {a.model}, "
          f"physics overrides {a.physics or 'none'}")
    t0 = time.perf_counter()
    mu = a.shapes_mu
    if a.study in ("shapes", "all") and mu is None:
        mu = identify_shapes_mu(a, physics)
    todo = cells(a.study, a.model, mu)
    jobs = [(c, physics, a.model, k, a.seed) for c in todo for k in range(a.runs)]
    with ProcessPoolExecutor(a.jobs) as pool:
        res = list(pool.map(_job, jobs, chunksize=2))
    wall = time.perf_counter() - t0
    hdr = (f"{'study':<9} {'prim':<4} {'object':<12} {'paper (x, y, θ) ± σ':<40} {'ours (x, y, θ) ± σ':<40} "
           f"{'x ratio':>7} {'Δθ':>6} {'Δθ2π':>6} {'ok':>3} {'rej':>3}")
    print(hdr)
    print("-" * len(hdr))
    passed = total = 0
    for i, c in enumerate(todo):
        rs = res[i * a.runs:(i + 1) * a.runs]
        d = np.array([r[1] for r in rs if r[0]], float)
        rej = sum(1 for r in rs if not r[0])
        obj = f"{c.shape or 'cylinder'} {c.mass_g or 30:g} g"
        paper = _fmt(c.paper_mean, c.paper_sd)
        if len(d) < 2:
            print(f"{c.study:<9} {c.primitive:<4} {obj:<12} {paper:<40} {'(too few good runs)':<40} rej {rej}")
            continue
        d[:, 2] *= -1.0                                    # measured ccw -> file θ in the "cw" sense
        m, s = d.mean(0), d.std(0, ddof=1)
        ratio = m[0] / c.paper_mean[0]
        dth = m[2] - c.paper_mean[2]
        dth2 = math.remainder(dth, 2 * math.pi)
        ok = abs(ratio - 1) <= 0.2 and (c.study != "§3.3.4" or abs(dth2) <= 0.5)
        passed, total = passed + ok, total + 1
        print(f"{c.study:<9} {c.primitive:<4} {obj:<12} {paper:<40} {_fmt(tuple(m), tuple(s)):<40} "
              f"{ratio:7.2f} {dth:+6.2f} {dth2:+6.2f} {'yes' if ok else 'no':>3} {rej:>3}")
    print(f"must-show cells passed {passed}/{total} (x within 20 %; §3.3.4 also θ within 0.5 rad mod 2π); "
          f"{len(jobs)} runs in {wall:.1f} s wall, {wall / max(len(jobs), 1) * a.jobs:.2f} s per run per job")
    return 0


def identify_shapes_mu(a: argparse.Namespace, physics: PhysicsParams) -> float:
    """μ_o of the 23 g objects such that the cylinder's U1 x is Table 3.1's 38.8 cm (the one fitted cell)."""
    if a.physics:
        raise SystemExit("--physics with the shapes study: give --shapes-mu too (identify runs the default physics)")
    target = TABLE_3_1[("U1", "cylinder")][0][0]
    make = executor_maker("world", "U1", "mu", scenario="paper_fig3_9", model=a.model,
                          fixed={"shape": "cylinder", "mass": 23.0})
    t = time.perf_counter()
    res = identify(make, param="mu", component="x", target=target, lo=0.05, hi=0.6655, runs=8, seed=a.seed,
                   jobs=a.jobs)
    print(f"Table 3.1 objects' floor μ identified from the U1 cylinder cell (x = {target} cm): {res.value:.3f} "
          f"({len(res.evaluations)} evaluations of 8 runs, {time.perf_counter() - t:.1f} s); the other cells "
          f"are predictions")
    return res.value


def _fmt(m: tuple[float, ...], s: tuple[float, ...]) -> str:
    return f"({m[0]:.1f}, {m[1]:.1f}, {m[2]:.2f}) ± ({s[0]:.1f}, {s[1]:.1f}, {s[2]:.2f})"


if __name__ == "__main__":
    sys.exit(main())

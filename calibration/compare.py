"""`tailbot calibrate compare A.json B.json`: model drift between two model files.

For each primitive both files have, the displacement (and robot end) Gaussians side by side with
the Bhattacharyya distance

    D_B = 1/8 d^T S^-1 d + 1/2 ln( det S / sqrt(det S_a det S_b) ),  S = (S_a + S_b) / 2,

and the two Kullback-Leibler divergences.  The displacement's rotation is continuous (a full turn
is a real difference, calibration/README.md "Rotation convention"), so its d is a plain difference;
the robot's end heading is a pose and its d is wrapped to [-pi, pi).
Covariances may be singular (the dissertation's Sigma_2 = diag(3, 0.1, 0)): the distance is then
taken on the subspace where S has support; a mean shift along a direction both models hold
exactly fixed is an infinite distance (reported as null with "singular": true).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

from calibration.fit import fit_gaussian
from calibration.model_merge import angle_dims
from groundstation.geometry import wrap_array
from groundstation.planning.model_file import DEFAULT_UNITS, Gaussian, PrimitiveModel, read_model_file

_REL_TOL = 1e-10


def _support(s: np.ndarray) -> np.ndarray:
    """Orthonormal basis (columns) of the range of a PSD matrix."""
    w, v = np.linalg.eigh((s + s.T) / 2)
    keep = w > _REL_TOL * max(1.0, float(np.max(np.abs(w))))
    return v[:, keep]


def _logdet(s: np.ndarray) -> float:
    sign, ld = np.linalg.slogdet(s)
    return ld if sign > 0 else -math.inf


def mean_diff(a: Gaussian, b: Gaussian, units: tuple[str, ...] = DEFAULT_UNITS, wrap: bool = False) -> np.ndarray:
    d = b.mean - a.mean
    if not wrap:
        return d
    ang = angle_dims(units)
    d[ang] = wrap_array(d[ang])
    return d


def bhattacharyya(a: Gaussian, b: Gaussian, units: tuple[str, ...] = DEFAULT_UNITS, wrap: bool = False) -> float:
    """D_B between two Gaussians (math.inf when they live on disjoint affine subspaces)."""
    d = mean_diff(a, b, units, wrap)
    s = (a.cov + b.cov) / 2
    u = _support(s)
    if u.shape[1] == 0:
        return 0.0 if np.allclose(d, 0) else math.inf
    if np.linalg.norm(d - u @ (u.T @ d)) > 1e-9 * max(1.0, float(np.linalg.norm(d))):
        return math.inf
    sp, ap, bp, dp = u.T @ s @ u, u.T @ a.cov @ u, u.T @ b.cov @ u, u.T @ d
    maha = float(dp @ np.linalg.solve(sp, dp))
    la, lb = _logdet(ap), _logdet(bp)
    if not (math.isfinite(la) and math.isfinite(lb)):
        return math.inf         # one model is degenerate where the other is not
    return max(0.0, maha / 8 + 0.5 * (_logdet(sp) - 0.5 * (la + lb)))


def kl(a: Gaussian, b: Gaussian, units: tuple[str, ...] = DEFAULT_UNITS, wrap: bool = False) -> float:
    """KL(a || b) on the support of b (math.inf when a has mass where b has none)."""
    d = mean_diff(a, b, units, wrap)
    u = _support(b.cov)
    if u.shape[1] == 0:
        return 0.0 if np.allclose(d, 0) and np.allclose(a.cov, 0) else math.inf
    resid = a.cov - u @ (u.T @ a.cov @ u) @ u.T
    if np.linalg.norm(d - u @ (u.T @ d)) > 1e-9 * max(1.0, float(np.linalg.norm(d))) or \
            np.max(np.abs(resid)) > 1e-9 * max(1.0, float(np.max(np.abs(a.cov)))):
        return math.inf
    ap, bp, dp = u.T @ a.cov @ u, u.T @ b.cov @ u, u.T @ d
    la = _logdet(ap)
    if not math.isfinite(la):
        return math.inf
    k = u.shape[1]
    return max(0.0, 0.5 * (float(np.trace(np.linalg.solve(bp, ap))) + float(dp @ np.linalg.solve(bp, dp))
                           - k + _logdet(bp) - la))


def _num(x: float) -> float | None:
    return None if not math.isfinite(x) else round(x, 6)


def _gauss_cmp(a: Gaussian, b: Gaussian, units: tuple[str, ...], wrap: bool = False) -> dict[str, Any]:
    db = bhattacharyya(a, b, units, wrap)
    return {"a": {"mean": a.mean.tolist(), "cov": a.cov.tolist(), "samples": a.samples},
            "b": {"mean": b.mean.tolist(), "cov": b.cov.tolist(), "samples": b.samples},
            "mean_diff": mean_diff(a, b, units, wrap).tolist(), "bhattacharyya": _num(db),
            "kl_ab": _num(kl(a, b, units, wrap)), "kl_ba": _num(kl(b, a, units, wrap)), "singular": not math.isfinite(db)}


def _displacement(p: PrimitiveModel) -> Gaussian | None:
    """The entry's displacement Gaussian; for a table, the Gaussian fitted to its samples."""
    if p.displacement is not None:
        return p.displacement
    if p.table is not None and len(p.table) >= 2:
        return fit_gaussian(p.table, p.units)
    return None


def compare_models(path_a: str, path_b: str) -> dict[str, Any]:
    """The JSON document `--json` prints."""
    ma, mb = read_model_file(path_a), read_model_file(path_b)
    out: dict[str, Any] = {"a": path_a, "b": path_b, "primitives": {},
                           "only_in_a": sorted(set(ma.primitives) - set(mb.primitives)),
                           "only_in_b": sorted(set(mb.primitives) - set(ma.primitives))}
    for name in sorted(set(ma.primitives) & set(mb.primitives)):
        pa, pb = ma.primitives[name], mb.primitives[name]
        e: dict[str, Any] = {"kind": [pa.kind, pb.kind]}
        ga, gb = _displacement(pa), _displacement(pb)
        if ga is not None and gb is not None:
            e["displacement"] = _gauss_cmp(ga, gb, pa.units)
        if pa.robot_end is not None and pb.robot_end is not None:
            e["robot_end"] = _gauss_cmp(pa.robot_end, pb.robot_end, DEFAULT_UNITS, wrap=True)
        if pa.l_min is not None or pb.l_min is not None:
            e["L_min"] = [pa.l_min, pb.l_min]
        out["primitives"][name] = e
    return out


def register(sub: Any) -> None:
    """`tailbot calibrate compare A.json B.json`."""
    p = sub.add_parser("compare", help="compare two model files (Bhattacharyya distance per primitive)",
                       description="Show each primitive's displacement and robot-end means and covariances "
                                   "from two model files side by side, with the Bhattacharyya distance and "
                                   "KL divergences, so a lab sees model drift.")
    p.add_argument("a", help="first model file (or shipped name, e.g. paper)")
    p.add_argument("b", help="second model file")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=_cmd_compare)


def _fmt(v: list[float]) -> str:
    return "[" + ", ".join(f"{x:9.4f}" for x in v) + "]"


def _cmd_compare(args: argparse.Namespace) -> int:
    doc = compare_models(args.a, args.b)
    if args.json:
        print(json.dumps(doc))
        return 0
    print(f"A = {args.a}\nB = {args.b}")
    for name, e in doc["primitives"].items():
        print(f"{name} ({e['kind'][0]} / {e['kind'][1]})")
        for part in ("displacement", "robot_end"):
            if part not in e:
                continue
            c = e[part]
            db = "inf (singular)" if c["bhattacharyya"] is None else f"{c['bhattacharyya']:.4f}"
            print(f"  {part}: Bhattacharyya {db}")
            print(f"    mean A {_fmt(c['a']['mean'])}   B {_fmt(c['b']['mean'])}")
            for i in range(3):
                print(f"    cov  A {_fmt(c['a']['cov'][i])}   B {_fmt(c['b']['cov'][i])}")
        if "L_min" in e:
            print(f"  L_min A {e['L_min'][0]}  B {e['L_min'][1]} cm")
    for side in ("only_in_a", "only_in_b"):
        if doc[side]:
            print(f"{side.replace('_', ' ')}: {', '.join(doc[side])}")
    return 0

"""Primitive model files (docs/model-file.md, schema 1): write and merge what calibration measured.

Reading and validating is `groundstation.planning.model_file` (one reader for the planner and for
calibration); this module turns fitted entries back into a file that reader accepts, and pools or
replaces the entries of two files (Kim 2017, eqs 3.9 and 3.10: the object displacement and the
robot's end pose per primitive). The folder `calibration/models/` holds the shipped files.
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.errors import BadInput
from groundstation.geometry import wrap_array
from groundstation.planning.model_file import (
    DEFAULT_UNITS,
    Gaussian,
    ModelFile,
    PrimitiveModel,
    parse_model_file,
)


def today() -> str:
    return _dt.date.today().isoformat()


# ----------------------------------------------------------------------------------------- writing


def _g_dict(g: Gaussian) -> dict[str, Any]:
    return {"mean": [round(float(x), 6) for x in g.mean], "cov": cov_to_json(g.cov)}


def cov_to_json(cov: np.ndarray) -> list[list[float]]:
    """Printed digits that stay positive semi-definite: a fit from few runs is singular (rank < 3) and
    rounding to fixed decimals made its zero eigenvalue slightly negative, which loaders reject."""
    c = (np.asarray(cov, float) + np.asarray(cov, float).T) / 2
    w, v = np.linalg.eigh(c)
    c = (v * np.clip(w, 0.0, None)) @ v.T
    c = (c + c.T) / 2
    out = np.array([[float(f"{x:.12g}") for x in row] for row in c])
    lift = -float(np.linalg.eigvalsh(out)[0])
    if lift > 0:
        out = out + np.eye(len(out)) * float(f"{2 * lift:.3g}")
    return [[float(x) for x in row] for row in out]


def primitive_to_dict(p: PrimitiveModel) -> dict[str, Any]:
    d: dict[str, Any] = {"kind": p.kind, "units": list(p.units)}
    if p.displacement is not None:
        d.update(_g_dict(p.displacement))
    if p.robot_end is not None:
        d["robot_end"] = _g_dict(p.robot_end)
    if p.samples is not None:
        d["samples"] = p.samples
    if p.l_min is not None:
        d["L_min_cm"] = round(p.l_min, 6)
    if p.l_min_var is not None:
        d["L_min_var_cm2"] = round(p.l_min_var, 6)
    if p.noise is not None:
        d["noise_cov"] = _g_dict(p.noise)["cov"]
    if p.table is not None:
        d["samples_table"] = [[round(float(x), 6) for x in row] for row in p.table]
    for key in ("source", "created"):
        if getattr(p, key) is not None:
            d[key] = getattr(p, key)
    if p.history:
        d["history"] = list(p.history)
    d.update(p.extra)
    return d


def model_to_dict(m: ModelFile) -> dict[str, Any]:
    d: dict[str, Any] = {"schema": m.schema, "source": m.source, "created": m.created}
    d.update(m.extra)
    d["primitives"] = {name: primitive_to_dict(p) for name, p in m.primitives.items()}
    return d


def save_model(m: ModelFile, path: str | Path) -> Path:
    """Validate (by re-parsing) and write atomically, so a crash never leaves half a model file."""
    path = Path(path)
    doc = model_to_dict(m)
    parse_model_file(json.loads(json.dumps(doc)), str(path))
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


# ------------------------------------------------------------------------------------------ merging


def angle_dims(units: tuple[str, ...]) -> np.ndarray:
    return np.array([u == "rad" for u in units])


def pool(a: Gaussian, b: Gaussian, units: tuple[str, ...] = DEFAULT_UNITS, wrap: bool = False) -> Gaussian:
    """Pooled mean and unbiased covariance of two sample sets known only by (n, mean, cov).

    (n-1) S = (na-1) Sa + (nb-1) Sb + na nb / n (ma-mb)(ma-mb)^T, the exact covariance of the union.
    Displacement rotations are continuous (calibration/README.md), so they pool as plain numbers;
    wrap=True (the robot's end heading, a pose) uses the wrapped difference, so 6.2 rad and 0.1 rad
    pool near 0 and the pooled mean keeps the first model's branch of 2 pi.
    """
    if a.samples is None or b.samples is None:
        raise BadInput("cannot pool models without 'samples' counts; use merge mode 'replace' or add the counts")
    na, nb = a.samples, b.samples
    n = na + nb
    d = b.mean - a.mean
    ang = angle_dims(units)
    if wrap:
        d[ang] = wrap_array(d[ang])
    mean = a.mean + d * (nb / n)
    cov = ((na - 1) * a.cov + (nb - 1) * b.cov + np.outer(d, d) * (na * nb / n)) / (n - 1)
    return Gaussian(mean=mean, cov=(cov + cov.T) / 2, samples=n)


def _provenance(p: PrimitiveModel, file_source: str, file_created: str) -> dict[str, Any]:
    return {"source": p.source or file_source, "created": p.created or file_created, "samples": p.samples}


def merge_primitive(a: PrimitiveModel, b: PrimitiveModel, mode: str = "pool",
                    a_file: tuple[str, str] = ("", ""), b_file: tuple[str, str] = ("", "")) -> PrimitiveModel:
    """Combine two entries of one primitive: 'pool' the sample statistics, or 'replace' a by b."""
    hist = a.history + (_provenance(a, *a_file),) + b.history + (_provenance(b, *b_file),)
    if mode == "replace":       # b's statistics; a's other parameters (speeds, geometry) stay unless b sets them
        # a loop-calibrated U0 (per_d, calibration/fit.py) measures no L_min: the tail study's stays
        keep = {"l_min": a.l_min, "l_min_var": a.l_min_var} if b.l_min is None else {}
        return replace(b, history=hist, created=b.created or today(), extra={**a.extra, **b.extra}, **keep)
    if mode != "pool":
        raise BadInput(f"merge mode {mode!r} is unknown; use 'pool' or 'replace'")
    if a.kind != b.kind or a.units != b.units:
        raise BadInput(f"primitive {a.name}: cannot pool kind {a.kind} {list(a.units)} with kind {b.kind} "
                       f"{list(b.units)}; use merge mode 'replace'")
    disp = pool(a.displacement, b.displacement, a.units) if a.displacement and b.displacement else None
    rob = pool(a.robot_end, b.robot_end, ("cm", "cm", "rad"), wrap=True) if a.robot_end and b.robot_end else None
    if (a.displacement is None) != (b.displacement is None):
        raise BadInput(f"primitive {a.name}: only one model has a displacement mean/cov; use merge mode 'replace'")
    l_min, l_var = a.l_min, a.l_min_var
    if a.l_min is not None and b.l_min is not None:
        if a.samples is None or b.samples is None:
            raise BadInput(f"primitive {a.name}: cannot pool L_min without 'samples'; use merge mode 'replace'")
        pooled = pool(Gaussian(np.array([a.l_min, 0, 0]), np.diag([a.l_min_var or 0.0, 0, 0]), a.samples),
                      Gaussian(np.array([b.l_min, 0, 0]), np.diag([b.l_min_var or 0.0, 0, 0]), b.samples),
                      ("cm", "cm", "cm"))
        l_min, l_var = float(pooled.mean[0]), float(pooled.cov[0, 0])
    noise = a.noise
    if a.noise is not None and b.noise is not None:
        noise = pool(a.noise, b.noise, a.units)
    table = a.table if b.table is None else b.table if a.table is None else np.vstack([a.table, b.table])
    n = (a.samples or 0) + (b.samples or 0) or None
    if a.kind == "table" and table is not None:
        n = len(table)
    return replace(a, displacement=disp, robot_end=rob, samples=n, l_min=l_min, l_min_var=l_var, noise=noise,
                   table=table,
                   history=hist, source="pooled", created=today(), extra={**a.extra, **b.extra})


def merge_models(a: ModelFile, b: ModelFile, mode: str = "pool") -> ModelFile:
    """Every primitive of a and b; those in both are merged with `merge_primitive`."""
    prims = dict(a.primitives)
    for name, pb in b.primitives.items():
        prims[name] = (merge_primitive(prims[name], pb, mode, (a.source, a.created), (b.source, b.created))
                       if name in prims else pb)
    tail = f" + {b.source} ({mode})"
    # the same campaign merged again (a recalibration) is said once, not once per rerun
    src = a.source if a.source == b.source or a.source.endswith(tail) else a.source + tail
    return ModelFile(primitives=prims, source=src, created=today(), extra={**a.extra, **b.extra})

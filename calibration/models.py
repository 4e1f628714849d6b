"""Primitive model files (CONTRACTS.md "Model file", schema 1): read, validate, write, merge.

A model file holds, per motion primitive, the distribution of the object's displacement in the
primitive frame (cm, cm, rad) and of the robot's end pose relative to the object (Kim 2017, eqs
3.9 and 3.10).  The planner samples particles from it, so a bad covariance must never get in:
every problem is a `BadInput` naming the file, the primitive, the key and the fix.

Note: this module is `calibration.models`; the folder `calibration/models/` beside it holds the
shipped model files (package data, no `__init__.py`), found by `model_path("paper")`.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.errors import BadInput

SCHEMA = 1
KINDS = ("analytic", "gaussian", "table")
DEFAULT_UNITS = ("cm", "cm", "rad")
MODELS_DIR = Path(__file__).resolve().parent / "models"
_PSD_TOL = 1e-9

# Keys this module interprets; any other key of a primitive entry is kept verbatim (planner extras).
_KNOWN = {"kind", "units", "mean", "cov", "robot_end", "samples", "source", "created", "history",
          "L_min_cm", "L_min_var_cm2", "noise_cov", "samples_table"}


@dataclass(frozen=True)
class Gaussian:
    """Mean and (unbiased) covariance of a 3-vector; `samples` is how many runs it came from (None: unknown)."""

    mean: np.ndarray
    cov: np.ndarray
    samples: int | None = None


@dataclass(frozen=True)
class PrimitiveModel:
    """One primitive's entry: its kind, the object displacement model and the robot end-pose model."""

    name: str
    kind: str
    units: tuple[str, ...] = DEFAULT_UNITS
    displacement: Gaussian | None = None          # gaussian (and optionally analytic) primitives
    robot_end: Gaussian | None = None
    samples: int | None = None
    source: str | None = None
    created: str | None = None
    l_min: float | None = None                    # analytic U0: "L_min_cm"
    l_min_var: float | None = None                # analytic U0: "L_min_var_cm2"
    noise: Gaussian | None = None                 # analytic: "noise_cov", zero-mean residual about eq 3.8
    table: np.ndarray | None = None               # kind "table": "samples_table", (n, 3) raw displacements
    history: tuple[dict[str, Any], ...] = ()      # provenance of merged/replaced entries
    extra: dict[str, Any] = field(default_factory=dict)        # unknown keys, kept verbatim


@dataclass(frozen=True)
class ModelFile:
    """A whole model file."""

    primitives: dict[str, PrimitiveModel]
    source: str = ""
    created: str = ""
    schema: int = SCHEMA
    extra: dict[str, Any] = field(default_factory=dict)


def today() -> str:
    return _dt.date.today().isoformat()


# ----------------------------------------------------------------------------------------- reading


def model_path(ref: str | Path) -> Path:
    """A shipped model name ("paper") or a path to a JSON file."""
    p = Path(ref)
    if p.suffix == "" and not p.exists():
        p = MODELS_DIR / f"{ref}.json"
    return p


def load_model(ref: str | Path) -> ModelFile:
    path = model_path(ref)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInput(f"{path}: cannot read model file ({exc}); check the path or use a shipped name "
                       f"such as 'paper'") from exc
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise BadInput(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg}); fix the syntax") from exc
    return parse_model(doc, str(path))


def parse_model(doc: Any, where: str = "<model>") -> ModelFile:
    """Validate a decoded model document and return it as dataclasses."""
    if not isinstance(doc, dict):
        raise BadInput(f"{where}: a model file is a JSON object with 'schema' and 'primitives'")
    if doc.get("schema") != SCHEMA:
        raise BadInput(f"{where}: key 'schema' is {doc.get('schema')!r}; this tailbot reads schema {SCHEMA}")
    prims = doc.get("primitives")
    if not isinstance(prims, dict) or not prims:
        raise BadInput(f"{where}: key 'primitives' must be a non-empty object mapping names (U0, U1, ...) "
                       f"to entries")
    out = {name: _parse_primitive(name, entry, where) for name, entry in prims.items()}
    extra = {k: v for k, v in doc.items() if k not in {"schema", "primitives", "source", "created"}}
    return ModelFile(primitives=out, source=str(doc.get("source", "")), created=str(doc.get("created", "")),
                     extra=extra)


def _parse_primitive(name: str, e: Any, where: str) -> PrimitiveModel:
    at = f"{where}: primitive {name}"
    if not isinstance(e, dict):
        raise BadInput(f"{at}: entry must be an object with at least 'kind'")
    kind = e.get("kind")
    if kind not in KINDS:
        raise BadInput(f"{at}: key 'kind' is {kind!r}; use one of {', '.join(KINDS)}")
    units = e.get("units", list(DEFAULT_UNITS))
    if (not isinstance(units, list) or len(units) != 3 or not all(isinstance(u, str) for u in units)):
        raise BadInput(f"{at}: key 'units' must be a list of 3 unit names such as {list(DEFAULT_UNITS)}")
    samples = _samples(e, "samples", at)
    disp = None
    if kind == "gaussian" or "mean" in e or "cov" in e:
        if "mean" not in e or "cov" not in e:
            raise BadInput(f"{at}: kind {kind} needs both 'mean' (3 numbers) and 'cov' (3x3); add the missing key")
        disp = _gaussian(e, at, "", samples)
    l_min = _positive(e, "L_min_cm", at) if "L_min_cm" in e else None
    l_min_var = _positive(e, "L_min_var_cm2", at, allow_zero=True) if "L_min_var_cm2" in e else None
    noise = None
    if "noise_cov" in e:
        nc = _array(e["noise_cov"], (3, 3), f"{at}: key 'noise_cov'", "a 3x3 list of lists")
        check_cov(nc, f"{at}: key 'noise_cov'")
        noise = Gaussian(np.zeros(3), nc, samples)
    table = None
    if kind == "table" or "samples_table" in e:
        if "samples_table" not in e:
            raise BadInput(f"{at}: kind table needs key 'samples_table': a list of [x cm, y cm, theta rad] rows")
        t = e["samples_table"]
        n = len(t) if isinstance(t, list) else 0
        table = _array(t, (max(n, 1), 3), f"{at}: key 'samples_table'",
                       "a non-empty list of [x cm, y cm, theta rad] rows")
        samples = samples or len(table)
    robot_end = None
    if "robot_end" in e:
        r = e["robot_end"]
        if not isinstance(r, dict) or "mean" not in r or "cov" not in r:
            raise BadInput(f"{at}: key 'robot_end' must be an object with 'mean' and 'cov'")
        robot_end = _gaussian(r, at, "robot_end.", _samples(r, "samples", at + " robot_end") or samples)
    history = e.get("history", [])
    if not isinstance(history, list) or not all(isinstance(h, dict) for h in history):
        raise BadInput(f"{at}: key 'history' must be a list of objects (provenance records)")
    return PrimitiveModel(
        name=name, kind=kind, units=tuple(units), displacement=disp, robot_end=robot_end, samples=samples,
        source=_opt_str(e, "source"), created=_opt_str(e, "created"), l_min=l_min, l_min_var=l_min_var,
        noise=noise, table=table, history=tuple(history), extra={k: v for k, v in e.items() if k not in _KNOWN})


def _opt_str(e: dict, key: str) -> str | None:
    return None if e.get(key) is None else str(e[key])


def _samples(e: dict, key: str, at: str) -> int | None:
    if key not in e or e[key] is None:
        return None
    v = e[key]
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise BadInput(f"{at}: key '{key}' is {v!r}; it must be a positive whole number of runs")
    return v


def _positive(e: dict, key: str, at: str, allow_zero: bool = False) -> float:
    v = e[key]
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or v < 0 or (v == 0 and not allow_zero):
        raise BadInput(f"{at}: key '{key}' is {v!r}; it must be a finite number "
                       f"{'>= 0' if allow_zero else '> 0'}")
    return float(v)


def _gaussian(e: dict, at: str, prefix: str, samples: int | None) -> Gaussian:
    mean = _array(e["mean"], (3,), f"{at}: key '{prefix}mean'", "a list of 3 numbers [x cm, y cm, theta rad]")
    cov = _array(e["cov"], (3, 3), f"{at}: key '{prefix}cov'", "a 3x3 list of lists")
    check_cov(cov, f"{at}: key '{prefix}cov'")
    return Gaussian(mean=mean, cov=cov, samples=samples)


def _array(v: Any, shape: tuple[int, ...], at: str, what: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError) as exc:
        raise BadInput(f"{at} must be {what} (got {v!r})") from exc
    if a.shape != shape:
        raise BadInput(f"{at} has shape {a.shape}; it must be {what}")
    if not np.all(np.isfinite(a)):
        raise BadInput(f"{at} contains NaN or infinity; re-fit the primitive or fix the numbers")
    return a


def check_cov(cov: np.ndarray, at: str) -> None:
    """A covariance must be symmetric positive semi-definite (up to rounding in the printed digits)."""
    scale = max(1.0, float(np.max(np.abs(cov))))
    if not np.allclose(cov, cov.T, rtol=0, atol=1e-6 * scale):
        raise BadInput(f"{at} is not symmetric (cov[i][j] != cov[j][i]); a covariance must be symmetric "
                       f"positive semi-definite: make the off-diagonal pairs equal")
    w = np.linalg.eigvalsh((cov + cov.T) / 2)
    if w[0] < -_PSD_TOL * scale * 1e3:
        raise BadInput(f"{at} is not positive semi-definite (smallest eigenvalue {w[0]:.4g}); a covariance "
                       f"must be symmetric positive semi-definite: re-fit it from samples")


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
    parse_model(json.loads(json.dumps(doc)), str(path))
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


# ------------------------------------------------------------------------------------------ merging


def angle_dims(units: tuple[str, ...]) -> np.ndarray:
    return np.array([u == "rad" for u in units])


def wrap_pi(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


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
        d[ang] = wrap_pi(d[ang])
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

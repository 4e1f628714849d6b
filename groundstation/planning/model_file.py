"""The one reader of primitive-model files (docs/model-file.md, schema 1): name resolution, JSON, validation.

Why: the planner (`planning.models.load_model`) and calibration (`calibration.model_merge`, which
writes and merges these files) used to parse the format twice, with different rules for what a
name means and different error messages. Both now read through `read_model_file`, so a file means
the same thing, and a bad file fails with the same message, from every entry point.

The result is the file as written (cm, cm, rad; theta in the entry's `rotation` sense): every key
this module interprets is validated here, every other key is kept verbatim in `extra` for the
planner (`robot`, `tail`, `motion`, geometry...) or for a later write.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from groundstation.errors import BadInput

SCHEMA = 1
KINDS = ("analytic", "gaussian", "table")
DEFAULT_UNITS = ("cm", "cm", "rad")
_PSD_TOL = 1e-9

# Keys this module interprets; any other key of a primitive entry is kept verbatim (planner extras).
KNOWN_KEYS = frozenset({"kind", "units", "mean", "cov", "robot_end", "samples", "source", "created", "history",
                        "L_min_cm", "L_min_var_cm2", "noise_cov", "samples_table"})
_TOP_KEYS = frozenset({"schema", "primitives", "source", "created"})


@dataclass(frozen=True)
class Gaussian:
    """Mean and (unbiased) covariance of a 3-vector; `samples` is how many runs it came from (None: unknown)."""

    mean: np.ndarray
    cov: np.ndarray
    samples: int | None = None


@dataclass(frozen=True)
class PrimitiveModel:
    """One primitive's entry as written: its kind, the object displacement model and the robot end-pose model."""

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
    """A whole model file; `extra` holds the top-level keys other than schema/primitives/source/created."""

    primitives: dict[str, PrimitiveModel]
    source: str = ""
    created: str = ""
    schema: int = SCHEMA
    extra: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------------ names and files


def models_dir() -> Path:
    """calibration/models/ of the installed package (resolved via importlib.resources)."""
    return Path(str(resources.files("calibration") / "models"))


def resolve_model(ref: str | Path) -> Path:
    """A shipped model name ("paper") or a path to a JSON file, as one rule for every command.

    An existing `.json` file wins; a bare name (no suffix) is looked up in calibration/models/ first,
    then as a path.
    """
    p = Path(ref)
    if p.suffix == ".json" and p.is_file():
        return p
    shipped = models_dir() / f"{ref}.json"
    if not p.suffix and shipped.is_file():
        return shipped
    if p.is_file():
        return p
    known = ", ".join(sorted(q.stem for q in models_dir().glob("*.json")))
    raise BadInput(f"model {str(ref)!r} not found: give a model JSON path or a name in calibration/models/ ({known})")


def read_model_doc(ref: str | Path) -> tuple[Any, Path]:
    """The decoded JSON of a model file and the path it came from."""
    path = resolve_model(ref)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInput(f"{path}: cannot read model file ({exc}); check the path or use a shipped name "
                       f"such as 'paper'") from exc
    try:
        return json.loads(text), path
    except json.JSONDecodeError as exc:
        raise BadInput(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg}); fix the syntax") from exc


def read_model_file(ref: str | Path) -> ModelFile:
    """Resolve, read and validate a model file."""
    doc, path = read_model_doc(ref)
    return parse_model_file(doc, str(path))


# ------------------------------------------------------------------------------------------ validation


class EntryReader:
    """Checks one model document's values; every failure is `<file>: <key path>: <problem and fix>`."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, key: str, msg: str) -> NoReturn:
        raise BadInput(f"{self.where}: {key}: {msg}")

    def num(self, d: dict, key: str, prefix: str, default: float | None = None, positive: bool = False,
            lo: float | None = None) -> float:
        """A finite number (`default` when absent; absent and no default: an error)."""
        if key not in d:
            if default is None:
                self.fail(prefix + key, "missing; add it")
            return float(default)
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            self.fail(prefix + key, f"must be a finite number, got {v!r}")
        if positive and v <= 0:
            self.fail(prefix + key, f"must be > 0, got {v}")
        if lo is not None and v < lo:
            self.fail(prefix + key, f"must be >= {lo}, got {v}")
        return float(v)

    def count(self, d: dict, key: str, prefix: str) -> int | None:
        """A positive whole number of runs, or None when absent."""
        if d.get(key) is None:
            return None
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            self.fail(prefix + key, f"is {v!r}; it must be a positive whole number of runs")
        return v

    def matrix(self, d: dict, key: str, prefix: str, shape: tuple[int, ...], what: str = "") -> np.ndarray:
        """A finite array of `shape`; shape[0] == -1 is any non-empty number of rows."""
        what = what or ("a non-empty list of [x cm, y cm, theta rad] rows" if shape[0] == -1
                        else f"a {'x'.join(map(str, shape))} list of numbers")
        if key not in d:
            self.fail(prefix + key, f"missing; add {what}")
        try:
            a = np.asarray(d[key], dtype=float)
        except (TypeError, ValueError):
            self.fail(prefix + key, f"must be {what} (got {d[key]!r})")
        if shape[0] == -1:
            if a.ndim != 2 or a.shape[1] != shape[1] or a.shape[0] < 1:
                self.fail(prefix + key, f"has shape {a.shape}; it must be {what}")
        elif a.shape != shape:
            self.fail(prefix + key, f"has shape {a.shape}; it must be {what}")
        if not np.all(np.isfinite(a)):
            self.fail(prefix + key, "contains NaN or infinity; re-fit the primitive or fix the numbers")
        return a

    def cov(self, d: dict, key: str, prefix: str) -> np.ndarray:
        """A 3x3 covariance: symmetric positive semi-definite up to rounding in the printed digits."""
        c = self.matrix(d, key, prefix, (3, 3), "a 3x3 list of lists")
        problem = cov_problem(c)
        if problem:
            self.fail(prefix + key, problem)
        return c


def cov_problem(cov: np.ndarray) -> str:
    """Why `cov` is not a covariance ("" when it is one)."""
    scale = max(1.0, float(np.max(np.abs(cov))))
    if not np.allclose(cov, cov.T, rtol=0, atol=1e-6 * scale):
        return ("is not symmetric (cov[i][j] != cov[j][i]); a covariance must be symmetric "
                "positive semi-definite: make the off-diagonal pairs equal")
    w = np.linalg.eigvalsh((cov + cov.T) / 2)
    if w[0] < -_PSD_TOL * scale * 1e3:
        return (f"is not positive semi-definite (smallest eigenvalue {w[0]:.4g}); a covariance "
                f"must be symmetric positive semi-definite: re-fit it from samples")
    return ""


def parse_model_file(doc: Any, where: str = "<model>") -> ModelFile:
    """Validate a decoded model document and return it as dataclasses (values as written)."""
    r = EntryReader(where)
    if not isinstance(doc, dict):
        r.fail("(top level)", "a model file is a JSON object with 'schema' and 'primitives'")
    if doc.get("schema") != SCHEMA:
        r.fail("schema", f"is {doc.get('schema')!r}; this tailbot reads schema {SCHEMA}")
    prims = doc.get("primitives")
    if not isinstance(prims, dict) or not prims:
        r.fail("primitives", "must be a non-empty object mapping names (U0, U1, ...) to entries")
    out = {name: _parse_entry(r, str(name), entry) for name, entry in prims.items()}
    extra = {k: v for k, v in doc.items() if k not in _TOP_KEYS}
    return ModelFile(primitives=out, source=str(doc.get("source", "")), created=str(doc.get("created", "")),
                     extra=extra)


def _parse_entry(r: EntryReader, name: str, e: Any) -> PrimitiveModel:
    pre = f"primitives.{name}."
    if not isinstance(e, dict):
        r.fail(pre[:-1], "must be an object with at least 'kind'")
    kind = e.get("kind")
    if kind not in KINDS:
        r.fail(pre + "kind", f"is {kind!r}; use one of {', '.join(KINDS)}")
    units = e.get("units", list(DEFAULT_UNITS))
    if not isinstance(units, list) or len(units) != 3 or not all(isinstance(u, str) for u in units):
        r.fail(pre + "units", f"must be a list of 3 unit names such as {list(DEFAULT_UNITS)}")
    samples = r.count(e, "samples", pre)
    table = _table(r, e, kind, pre)
    history = e.get("history", [])
    if not isinstance(history, list) or not all(isinstance(h, dict) for h in history):
        r.fail(pre + "history", "must be a list of objects (provenance records)")
    noise = Gaussian(np.zeros(3), r.cov(e, "noise_cov", pre), samples) if "noise_cov" in e else None
    runs = samples or (len(table) if table is not None else None)      # a table counts its rows
    return PrimitiveModel(
        name=name, kind=kind, units=tuple(units), displacement=_displacement(r, e, kind, pre, samples),
        robot_end=_robot_end(r, e, pre, runs), samples=runs,
        source=_opt_str(e, "source"), created=_opt_str(e, "created"),
        l_min=r.num(e, "L_min_cm", pre, positive=True) if "L_min_cm" in e else None,
        l_min_var=r.num(e, "L_min_var_cm2", pre, lo=0.0) if "L_min_var_cm2" in e else None,
        noise=noise, table=table, history=tuple(history),
        extra={k: v for k, v in e.items() if k not in KNOWN_KEYS})


def _displacement(r: EntryReader, e: dict, kind: str, pre: str, samples: int | None) -> Gaussian | None:
    if kind != "gaussian" and "mean" not in e and "cov" not in e:
        return None
    if "mean" not in e or "cov" not in e:
        r.fail(pre + ("cov" if "mean" in e else "mean"),
               f"missing; kind {kind} needs both 'mean' (3 numbers) and 'cov' (3x3): add the missing key")
    return _gaussian(r, e, pre, samples)


def _robot_end(r: EntryReader, e: dict, pre: str, samples: int | None) -> Gaussian | None:
    if "robot_end" not in e:
        return None
    g = e["robot_end"]
    if not isinstance(g, dict) or "mean" not in g or "cov" not in g:
        r.fail(pre + "robot_end", "must be an object with 'mean' and 'cov'")
    return _gaussian(r, g, pre + "robot_end.", r.count(g, "samples", pre + "robot_end.") or samples)


def _table(r: EntryReader, e: dict, kind: str, pre: str) -> np.ndarray | None:
    if kind != "table" and "samples_table" not in e:
        return None
    if "samples_table" not in e:
        r.fail(pre + "samples_table", "missing; kind table needs key 'samples_table': a list of "
                                      "[x cm, y cm, theta rad] rows")
    return r.matrix(e, "samples_table", pre, (-1, 3))


def _gaussian(r: EntryReader, e: dict, pre: str, samples: int | None) -> Gaussian:
    mean = r.matrix(e, "mean", pre, (3,), "a list of 3 numbers [x cm, y cm, theta rad]")
    return Gaussian(mean=mean, cov=r.cov(e, "cov", pre), samples=samples)


def _opt_str(e: dict, key: str) -> str | None:
    return None if e.get(key) is None else str(e[key])

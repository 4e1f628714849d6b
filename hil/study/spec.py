"""Study files (TOML): a scenario, a trial count and axes whose cartesian product are the cells.

Why declarative: a lab adds its own matrix (another scenario, other preferences) without code.

    schema = 1
    name = "fig3_15"
    scenario = "paper_obstacle"
    trials = 10
    [[axis.path]]
    label = "Path-1"
    preferences = { time = 0.0003, accuracy = 1.0, safety = 0.1 }
    reference = { time_mean = 84.2, time_std = 9.17, collision_rate = 0.4, arrival_rate = 0.6 }

An axis entry may set: label (required), variant, primitives, preferences {time, accuracy,
safety}, model, scenario, max_time, and `reference` (the dissertation's figures for that cell:
time_mean, time_std, error_mean, collision_rate, arrival_rate).
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from groundstation.errors import BadInput

STUDIES_DIR = Path(__file__).resolve().parent.parent / "studies"
ENTRY_KEYS = {"label", "variant", "primitives", "preferences", "model", "scenario", "max_time", "reference"}
TOP_KEYS = {"schema", "name", "description", "scenario", "trials", "seed", "camera", "max_time", "axis",
            "arrival_radius"}
VARIANTS = ("simple", "adjustable", "adjustable+replanning")
PRIMITIVES = ("U0", "U1", "U2")
REFERENCE_KEYS = {"time_mean", "time_std", "error_mean", "error_min", "error_max", "collision_rate",
                  "arrival_rate"}


@dataclass(frozen=True)
class Cell:
    label: str
    scenario: str
    variant: str | None = None
    primitives: tuple[str, ...] | None = None
    preferences: dict[str, float] | None = None
    model: str | None = None
    max_time: float | None = None
    reference: dict[str, float] = field(default_factory=dict)

    @property
    def key(self) -> str:
        return self.label


@dataclass(frozen=True)
class Study:
    name: str
    source: str
    scenario: str
    trials: int
    seed: int
    camera: bool
    cells: tuple[Cell, ...]
    description: str = ""
    arrival_radius: float = 0.30


def resolve_study(ref: str) -> Path:
    """A study file path, or the name of a shipped study (hil/studies/NAME.toml)."""
    p = Path(ref)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise BadInput(f"study file {ref} not found; give a .toml file or a shipped name: {', '.join(shipped())}")
        return p
    q = STUDIES_DIR / f"{ref}.toml"
    if not q.is_file():
        raise BadInput(f"unknown study {ref!r}; shipped studies: {', '.join(shipped())}, or give a study file")
    return q


def shipped() -> list[str]:
    return sorted(p.stem for p in STUDIES_DIR.glob("*.toml"))


def load_study(ref: str) -> Study:
    path = resolve_study(ref)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise BadInput(f"{path}: {exc}") from exc
    return parse_study(doc, str(path))


def _fail(src: str, key: str, msg: str) -> BadInput:
    return BadInput(f"{src}: {key}: {msg}")


def _entry(src: str, axis: str, i: int, e: Any, default_scenario: str) -> dict[str, Any]:
    where = f"axis.{axis}[{i}]"
    if not isinstance(e, dict):
        raise _fail(src, where, "must be a table ([[axis.NAME]] entries)")
    unknown = set(e) - ENTRY_KEYS
    if unknown:
        raise _fail(src, f"{where}.{sorted(unknown)[0]}", f"unknown key; allowed: {', '.join(sorted(ENTRY_KEYS))}")
    if not isinstance(e.get("label"), str) or not e["label"]:
        raise _fail(src, f"{where}.label", "every axis entry needs a label (a short name for the cell)")
    out: dict[str, Any] = {"label": e["label"]}
    if "variant" in e:
        if e["variant"] not in VARIANTS:
            raise _fail(src, f"{where}.variant", f"must be one of {', '.join(VARIANTS)}, got {e['variant']!r}")
        out["variant"] = e["variant"]
    if "primitives" in e:
        prims = e["primitives"]
        if not isinstance(prims, list) or not prims or any(p not in PRIMITIVES for p in prims):
            raise _fail(src, f"{where}.primitives", f"must be a non-empty list of {', '.join(PRIMITIVES)}")
        out["primitives"] = tuple(prims)
    if "preferences" in e:
        out["preferences"] = check_preferences(e["preferences"], f"{src}: {where}.preferences")
    for k in ("model", "scenario"):
        if k in e:
            if not isinstance(e[k], str):
                raise _fail(src, f"{where}.{k}", "must be a string")
            out[k] = e[k]
    if "max_time" in e:
        out["max_time"] = _positive(src, f"{where}.max_time", e["max_time"])
    if "reference" in e:
        ref = e["reference"]
        if not isinstance(ref, dict) or set(ref) - REFERENCE_KEYS:
            raise _fail(src, f"{where}.reference", f"a table of {', '.join(sorted(REFERENCE_KEYS))}")
        out["reference"] = {k: float(v) for k, v in ref.items()}
    out.setdefault("scenario", default_scenario)
    return out


def check_preferences(p: Any, where: str) -> dict[str, float]:
    """{time, accuracy, safety}: finite and >= 0 (BadInput names the key)."""
    if not isinstance(p, dict):
        raise BadInput(f"{where}: must be a table {{ time = ..., accuracy = ..., safety = ... }}")
    out = {}
    for k, v in p.items():
        if k not in ("time", "accuracy", "safety"):
            raise BadInput(f"{where}: unknown preference {k!r}; use time, accuracy, safety")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise BadInput(f"{where}: {k} must be a finite number >= 0, got {v!r}")
        out[k] = float(v)
    return out


def _positive(src: str, key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise _fail(src, key, f"must be a positive number, got {v!r}")
    return float(v)


def parse_study(doc: dict[str, Any], src: str) -> Study:
    unknown = set(doc) - TOP_KEYS
    if unknown:
        raise _fail(src, sorted(unknown)[0], f"unknown key; allowed: {', '.join(sorted(TOP_KEYS))}")
    if doc.get("schema", 1) != 1:
        raise _fail(src, "schema", "only schema 1 is known")
    name = doc.get("name")
    scenario = doc.get("scenario")
    if not isinstance(name, str) or not name:
        raise _fail(src, "name", "a study needs a name")
    if not isinstance(scenario, str):
        raise _fail(src, "scenario", "a scenario file or shipped name")
    trials = doc.get("trials", 10)
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise _fail(src, "trials", f"must be a whole number >= 1, got {trials!r}")
    seed = doc.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _fail(src, "seed", f"must be a whole number >= 0, got {seed!r}")
    axes = doc.get("axis", {})
    if not isinstance(axes, dict) or not axes:
        raise _fail(src, "axis", "give at least one axis: [[axis.NAME]] entries with a label each")
    entries = []
    for axis, items in axes.items():
        if not isinstance(items, list) or not items:
            raise _fail(src, f"axis.{axis}", "must be an array of tables ([[axis.NAME]])")
        entries.append([_entry(src, axis, i, e, scenario) for i, e in enumerate(items)])
    cells = []
    for combo in itertools.product(*entries):
        merged: dict[str, Any] = {"scenario": scenario, "reference": {}}
        for e in combo:
            for k, v in e.items():
                if k == "reference":
                    merged["reference"] = {**merged["reference"], **v}
                elif k != "label":
                    merged[k] = v
        label = " / ".join(e["label"] for e in combo)
        cells.append(Cell(label=label, **merged))
    if doc.get("max_time") is not None:
        mt = _positive(src, "max_time", doc["max_time"])
        cells = [c if c.max_time is not None else Cell(**{**c.__dict__, "max_time": mt}) for c in cells]
    labels = [c.label for c in cells]
    if len(set(labels)) != len(labels):
        raise _fail(src, "axis", "two cells have the same label; give each axis entry its own label")
    return Study(name=name, source=src, scenario=scenario, trials=trials, seed=seed,
                 camera=bool(doc.get("camera", False)), cells=tuple(cells),
                 description=str(doc.get("description", "")),
                 arrival_radius=_positive(src, "arrival_radius", doc.get("arrival_radius", 0.30)))

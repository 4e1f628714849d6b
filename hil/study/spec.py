"""Study files (TOML): a scenario, a trial count and axes whose cartesian product are the cells.

Why declarative: a lab adds its own matrix (another scenario, other preferences) without code.

    schema = 1
    name = "fig3_15"
    scenario = "paper_obstacle"
    trials = 10
    [[axis.path]]
    label = "Path-1"
    preferences = { time = 0.0003, safety = 0.1 }
    reference = { time_mean = 84.2, time_std = 9.17, collision_rate = 0.4, arrival_rate = 0.6 }

`kind` says what one trial is (default "sim"):
- "sim": one seeded `tailbot sim` run. An axis entry may set: label (required), variant, primitives,
  preferences {time, accuracy, safety}, model, scenario, max_time, and `reference` (the
  dissertation's figures for that cell: time_mean, time_std, error_mean, collision_rate, arrival_rate).
- "primitive": one calibration run of one primitive (Kim 2017 §3.3.4, Table 3.1), by a calibration
  executor (`executor`: hil = the full loop, world = physics + in-process firmware executor). Entry
  keys: label, primitive (U0/U1/U2), shape, mass (g), mu, executor, camera, model, scenario, and
  `reference` {x_mean, x_std, y_mean, y_std, theta_mean, theta_std} (cm, cm, rad in the model-file
  convention). Trial k uses the campaign's seed `SeedSequence([seed, k])`, so a cell is run for run
  `tailbot calibrate primitives --seed SEED` with the same options.
- "plan_multi": one multi-object planning run (no HIL). Entry keys: label, algorithm (exact, basic,
  ons, anytime), scenario (a shipped multi-object scenario) or random {n, m, c1, c2, tail, size}
  (§4.5.1's random family; trial k plans the instance of seed `seed + k`), mode, time_limit (s), and
  `reference` {<algorithm>_time_s, <algorithm>_expanded} (the dissertation's figure for that
  algorithm on that instance).
- "sim_multi": one seeded multi-object `tailbot sim` run (Kim 2017 chapter 4 executed). Entry keys:
  label, scenario (a multi-object scenario) or random {n, m, shapes, tail, c1, c2, region} (§4.5.1's
  random family made executable, `groundstation.mocct.instances.lab_instance`: n and m a whole number
  or a range [lo, hi], shapes a list of F1, F2, F3, split; trial k runs the instance of seed `seed + k`
  with HIL seed `seed + k`), model, max_time, and `reference` {time_mean, success_rate}.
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
KINDS = ("sim", "primitive", "plan_multi", "sim_multi")
ENTRY_KEYS = {"label", "variant", "primitives", "preferences", "model", "scenario", "max_time", "reference"}
PARAM_KEYS = {"primitive": {"primitive", "shape", "mass", "mu", "executor", "camera"},
              "plan_multi": {"algorithm", "random", "mode", "time_limit"},
              "sim_multi": {"random"}}
TOP_KEYS = {"schema", "name", "description", "kind", "scenario", "trials", "seed", "camera", "max_time", "axis",
            "arrival_radius"}
EXECUTORS = ("hil", "world")
ALGORITHMS = ("exact", "basic", "ons", "anytime")
MODES = ("single", "pair", "both")
RANDOM_KEYS = {"n": int, "m": int, "c1": int, "c2": int, "tail": float, "size": float}
LAB_RANDOM_KEYS = ("n", "m", "shapes", "tail", "c1", "c2", "region")
VARIANTS = ("simple", "adjustable", "adjustable+replanning")
PRIMITIVES = ("U0", "U1", "U2")
REFERENCE_KEYS = {"sim": {"time_mean", "time_std", "error_mean", "error_min", "error_max", "collision_rate",
                          "arrival_rate"},
                  "primitive": {"x_mean", "x_std", "y_mean", "y_std", "theta_mean", "theta_std"},
                  "plan_multi": {f"{a}_{k}" for a in ALGORITHMS for k in ("time_s", "expanded")},
                  "sim_multi": {"time_mean", "success_rate"}}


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
    params: dict[str, Any] = field(default_factory=dict)     # the kind's own settings (primitive, plan_multi)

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
    kind: str = "sim"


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


def _entry(src: str, axis: str, i: int, e: Any, default_scenario: str, kind: str = "sim") -> dict[str, Any]:
    where = f"axis.{axis}[{i}]"
    if not isinstance(e, dict):
        raise _fail(src, where, "must be a table ([[axis.NAME]] entries)")
    allowed = ENTRY_KEYS | PARAM_KEYS.get(kind, set())
    unknown = set(e) - allowed
    if unknown:
        raise _fail(src, f"{where}.{sorted(unknown)[0]}",
                    f"unknown key for kind {kind!r}; allowed: {', '.join(sorted(allowed))}")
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
            out[k] = _beside(src, e[k])
    if "max_time" in e:
        out["max_time"] = _positive(src, f"{where}.max_time", e["max_time"])
    if "reference" in e:
        ref, keys = e["reference"], REFERENCE_KEYS[kind]
        if not isinstance(ref, dict) or set(ref) - keys or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in ref.values()):
            raise _fail(src, f"{where}.reference", f"a table of numbers, keys {', '.join(sorted(keys))}")
        out["reference"] = {k: float(v) for k, v in ref.items()}
    params = {k: e[k] for k in PARAM_KEYS.get(kind, set()) if k in e}
    if params:
        out["params"] = _params(src, where, kind, params)
    if kind not in ("plan_multi", "sim_multi") or "random" not in params:
        out.setdefault("scenario", default_scenario)
    return out


def _params(src: str, where: str, kind: str, p: dict[str, Any]) -> dict[str, Any]:
    """The kind's own keys, checked (BadInput names the key and what it accepts)."""
    out = dict(p)
    if "primitive" in p and p["primitive"] not in PRIMITIVES:
        raise _fail(src, f"{where}.primitive", f"must be one of {', '.join(PRIMITIVES)}, got {p['primitive']!r}")
    if "shape" in p:
        from groundstation.scenario import SHAPES

        if p["shape"] not in SHAPES:
            raise _fail(src, f"{where}.shape", f"must be one of {', '.join(SHAPES)}, got {p['shape']!r}")
    for k in ("mass", "mu", "time_limit"):
        if k in p:
            out[k] = _positive(src, f"{where}.{k}", p[k])
    if "executor" in p and p["executor"] not in EXECUTORS:
        raise _fail(src, f"{where}.executor", f"must be one of {', '.join(EXECUTORS)}, got {p['executor']!r}")
    if "camera" in p and not isinstance(p["camera"], bool):
        raise _fail(src, f"{where}.camera", "must be true or false")
    if "algorithm" in p and p["algorithm"] not in ALGORITHMS:
        raise _fail(src, f"{where}.algorithm", f"must be one of {', '.join(ALGORITHMS)}, got {p['algorithm']!r}")
    if "mode" in p and p["mode"] not in MODES:
        raise _fail(src, f"{where}.mode", f"must be one of {', '.join(MODES)}, got {p['mode']!r}")
    if "random" in p and kind == "sim_multi":
        out["random"] = _lab_random(src, f"{where}.random", p["random"])
    elif "random" in p:
        r = p["random"]
        if not isinstance(r, dict) or set(r) - set(RANDOM_KEYS) or "n" not in r:
            raise _fail(src, f"{where}.random", f"a table with n (objects) and any of {', '.join(sorted(RANDOM_KEYS))}")
        rr: dict[str, Any] = {}
        for k, v in r.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0 or (
                    RANDOM_KEYS[k] is int and not isinstance(v, int)):
                raise _fail(src, f"{where}.random.{k}", f"must be a positive {'whole ' if RANDOM_KEYS[k] is int else ''}"
                            f"number, got {v!r}")
            rr[k] = RANDOM_KEYS[k](v)
        out["random"] = rr
    return out


def _lab_random(src: str, where: str, r: Any) -> dict[str, Any]:
    """A sim_multi cell's random family: n, m whole numbers or [lo, hi]; shapes; tail m; c1, c2; region m."""
    from groundstation.mocct.instances import LAB_SHAPES

    if not isinstance(r, dict) or set(r) - set(LAB_RANDOM_KEYS):
        raise _fail(src, where, f"a table with any of {', '.join(LAB_RANDOM_KEYS)}")
    out: dict[str, Any] = {}
    for k in ("n", "m"):
        if k in r:
            v = r[k]
            ok = (isinstance(v, int) and not isinstance(v, bool) and v > 0) or (
                isinstance(v, list) and len(v) == 2 and all(isinstance(x, int) and not isinstance(x, bool) for x in v)
                and 0 < v[0] <= v[1])
            if not ok:
                raise _fail(src, f"{where}.{k}", f"a whole number > 0 or a range [lo, hi], got {v!r}")
            out[k] = v if isinstance(v, int) else (v[0], v[1])
    if "shapes" in r:
        sh = r["shapes"]
        if not isinstance(sh, list) or not sh or any(x not in LAB_SHAPES for x in sh):
            raise _fail(src, f"{where}.shapes", f"a non-empty list of {', '.join(LAB_SHAPES)}, got {sh!r}")
        out["shapes"] = tuple(sh)
    for k in ("c1", "c2"):
        if k in r:
            if isinstance(r[k], bool) or not isinstance(r[k], int) or r[k] < 1:
                raise _fail(src, f"{where}.{k}", f"a whole number >= 1, got {r[k]!r}")
            out[k] = r[k]
    for k in ("tail", "region"):
        if k in r:
            out[k] = _positive(src, f"{where}.{k}", r[k])
    return out


def _beside(src: str, ref: str) -> str:
    """A relative .json/.toml path is looked up beside the study file first (a lab keeps its model or
    scenario next to its study); shipped names and other paths are kept as given."""
    p = Path(ref)
    if p.suffix in (".json", ".toml") and not p.is_absolute():
        cand = Path(src).parent / p
        if cand.is_file():
            return str(cand.resolve())
    return ref


def check_preferences(p: Any, where: str) -> dict[str, float]:
    """Two of {time, accuracy, safety} (the third is 1 − the others) or all three summing to 1, each
    finite and >= 0 (BadInput names the key; groundstation.scenario.complete_preferences)."""
    from groundstation.scenario import complete_preferences

    if not isinstance(p, dict):
        raise BadInput(f"{where}: must be a table {{ time = ..., safety = ... }} (two of time, accuracy, safety)")
    complete_preferences(p, where)
    return {k: float(v) for k, v in p.items()}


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
    scenario = doc.get("scenario", "" if doc.get("kind") in ("plan_multi", "sim_multi") else None)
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
    kind = doc.get("kind", "sim")
    if kind not in KINDS:
        raise _fail(src, "kind", f"must be one of {', '.join(KINDS)}, got {kind!r}")
    axes = doc.get("axis", {})
    if not isinstance(axes, dict) or not axes:
        raise _fail(src, "axis", "give at least one axis: [[axis.NAME]] entries with a label each")
    entries = []
    for axis, items in axes.items():
        if not isinstance(items, list) or not items:
            raise _fail(src, f"axis.{axis}", "must be an array of tables ([[axis.NAME]])")
        entries.append([_entry(src, axis, i, e, scenario, kind) for i, e in enumerate(items)])
    cells = []
    for combo in itertools.product(*entries):
        merged: dict[str, Any] = {"scenario": scenario, "reference": {}, "params": {}}
        for e in combo:
            for k, v in e.items():
                if k in ("reference", "params"):
                    merged[k] = {**merged[k], **v}
                elif k != "label":
                    merged[k] = v
        if "random" in merged["params"]:
            merged["scenario"] = ""          # a generated instance, no scenario file
        label = " / ".join(e["label"] for e in combo)
        if kind == "primitive" and "primitive" not in merged["params"]:
            raise _fail(src, "axis", f"cell {label!r} names no primitive; give an axis entry primitive = \"U1\"")
        if kind == "plan_multi" and "algorithm" not in merged["params"]:
            raise _fail(src, "axis", f"cell {label!r} names no algorithm; give an axis entry algorithm = \"ons\"")
        if kind in ("plan_multi", "sim_multi") and not merged["scenario"] and "random" not in merged["params"]:
            raise _fail(src, "axis", f"cell {label!r} has no instance; give an axis entry scenario = \"paper_f2\" "
                        "or random = { n = 6, m = 2 }")
        cells.append(Cell(label=label, **merged))
    if doc.get("max_time") is not None:
        mt = _positive(src, "max_time", doc["max_time"])
        cells = [c if c.max_time is not None else Cell(**{**c.__dict__, "max_time": mt}) for c in cells]
    labels = [c.label for c in cells]
    if len(set(labels)) != len(labels):
        raise _fail(src, "axis", "two cells have the same label; give each axis entry its own label")
    return Study(name=name, source=src, scenario=scenario, trials=trials, seed=seed,
                 camera=bool(doc.get("camera", False)), cells=tuple(cells),
                 description=str(doc.get("description", "")), kind=kind,
                 arrival_radius=_positive(src, "arrival_radius", doc.get("arrival_radius", 0.30)))

"""Scenario files (docs/scenario.md, schema 1): load, validate and expose as frozen dataclasses.

The dataclasses themselves are in scenario_types.py (re-exported here); the semantic pass in scenario_check.py.

Every error names the file, the line (where the TOML text shows it), the key and the fix, and is a
`BadInput` so the CLI exits 2 with a one-line reason.
"""

from __future__ import annotations

import math
import re
import tomllib
from importlib import resources
from pathlib import Path

from groundstation.errors import BadInput
from groundstation.scenario_check import check_scenario
from groundstation.scenario_types import (
    GOAL_TERMS,
    SCHEMA,
    Arena,
    Camera,
    Goal,
    Marker,
    Object,
    Obstacle,
    PlannerSpec,
    Preferences,
    Robot,
    Scenario,
    Tag,
    Tail,
    Task,
)

SHAPES = ("cylinder", "square", "triangle", "star")
MAX_MU = 2.0                 # a floor friction coefficient above this is a typo (rubber on concrete ~1)
VARIANTS = ("simple", "adjustable", "adjustable+replanning")
DEFAULT_SCENARIO = "paper_fig3_9"

# Every key the loader accepts, by table ("" = top level, "[]" = each entry of an array of tables).
# docs/scenario.md documents each one (tests/cli/test_docs.py checks it).
KEYS: dict[str, frozenset[str]] = {
    "": frozenset({"schema", "name", "seed", "arena", "camera", "markers", "robots", "objects", "goals", "task",
                   "planner", "hil", "description"}),
    "arena": frozenset({"size", "obstacles"}),
    "arena.obstacles[]": frozenset({"polygon"}),
    "camera": frozenset({"calibration", "height", "resolution", "position"}),
    "markers[]": frozenset({"id", "position", "size", "yaw"}),
    "robots[]": frozenset({"id", "pose", "tail", "tag", "mass"}),
    "robots[].tail": frozenset({"length", "mass", "links"}),
    "objects[]": frozenset({"id", "pose", "shape", "size", "mass", "labels", "tag", "mu"}),
    "tag": frozenset({"id", "size", "height", "offset", "yaw"}),
    "goals[]": frozenset({"id", "position", "heading", "radius"}),
    "task": frozenset({"kind", "object", "goal", "formula", "capacity", "combine", "mode"}),
    "task.capacity": frozenset({"single", "pair", "kind"}),
    "planner": frozenset({"variant", "primitives", "preferences", "nodes", "particles", "model", "replan_threshold",
                          "goal_term", "wall_slide"}),
    "planner.preferences": frozenset({"time", "accuracy", "safety"}),
}


PREFERENCE_KEYS = ("time", "accuracy", "safety")
PREFERENCE_TOLERANCE = 1e-6


def complete_preferences(given: dict[str, float], where: str = "preferences") -> Preferences:
    """α from any two of time/accuracy/safety (the third is 1 − the others) or all three summing to 1.

    Why: §3.5.2.3 gives α two degrees of freedom, α3 = 1 − α1 − α2 (Figure 3.9 sets α1 with α3 = 0,
    §3.5.3 sets α1 and α3 for Figure 3.15); a vector that does not sum to 1 is a different
    experiment, so it is refused with the normalised vector to use instead."""
    unknown = [k for k in given if k not in PREFERENCE_KEYS]
    if unknown:
        raise BadInput(f"{where}: unknown preference {unknown[0]!r}; use two of time, accuracy, safety")
    for k, v in given.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise BadInput(f"{where}: {k} must be a finite number >= 0, got {v!r}")
    vals = {k: float(v) for k, v in given.items()}
    if len(vals) < 2:
        raise BadInput(f"{where}: give two of time, accuracy, safety (the third is 1 - the others, "
                       f"Kim 2017 §3.5.2.3), e.g. time=0.0003,safety=0.1; got {', '.join(vals) or 'none'}")
    total = sum(vals.values())
    if len(vals) == 3:
        if abs(total - 1.0) > PREFERENCE_TOLERANCE:
            norm = ", ".join(f"{k}={vals[k] / total:.6g}" for k in PREFERENCE_KEYS) if total > 0 else "none"
            raise BadInput(f"{where}: time + accuracy + safety must be 1 (Kim 2017 §3.5.2.3), got {total:.6g}; "
                           f"use the normalised vector {norm}, or give only two of them")
        return Preferences(**vals)
    missing = next(k for k in PREFERENCE_KEYS if k not in vals)
    if total > 1.0 + PREFERENCE_TOLERANCE:
        raise BadInput(f"{where}: {' + '.join(vals)} = {total:.6g} leaves no room for {missing} "
                       "(the three sum to 1, Kim 2017 §3.5.2.3); lower them")
    vals[missing] = max(0.0, 1.0 - total)
    return Preferences(**vals)


# --------------------------------------------------------------------------------------------- loading


def scenario_dir() -> Path:
    """Folder of the scenarios shipped with Tailbot (the dissertation's experiments)."""
    return Path(str(resources.files("hil") / "scenarios"))


def builtin_scenarios() -> list[str]:
    return sorted(p.stem for p in scenario_dir().glob("*.toml"))


def resolve_scenario(ref: str | Path | None) -> Path:
    """A path, or the name of a shipped scenario (`paper_fig3_9`), or None for the built-in default."""
    if ref is None:
        ref = DEFAULT_SCENARIO
    p = Path(ref)
    if p.is_file():
        return p
    shipped = scenario_dir() / f"{Path(str(ref)).stem}.toml"
    if not p.suffix and shipped.is_file():
        return shipped
    raise BadInput(
        f"scenario {str(ref)!r} not found: give a TOML file path or one of: {', '.join(builtin_scenarios())}"
    )


def load_scenario(ref: str | Path | None = None, *, check: bool = True) -> Scenario:
    """Read, parse and (with `check`, the default) run the semantic pass of scenario_check on a file.

    Every command loads its scenario here, so "valid" for `tailbot scenarios FILE` is what `plan`,
    `sim`, `run` and `track` accept. `check=False` gives the structural parse only."""
    path = resolve_scenario(ref)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInput(f"{path}: cannot read scenario file ({exc}); check the path and permissions") from exc
    sc = parse_scenario(text, path)
    if check:
        check_scenario(sc, text)
    return sc


def parse_scenario(text: str, path: Path | None = None) -> Scenario:
    where = str(path) if path else "<scenario>"
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(f"{where}: not valid TOML: {exc}") from exc
    return _Parser(text, where, path).scenario(doc)


class _Parser:
    """Turns the TOML document into dataclasses, reporting the first problem with its line."""

    def __init__(self, text: str, where: str, path: Path | None):
        self.lines = text.splitlines()
        self.where = where
        self.path = path

    # -- error helpers
    def _line(self, key: str) -> str:
        """Best-effort line of `key` (e.g. objects[1].tag.size): find its table header, then the leaf."""
        parts = key.split(".")
        start, end = 0, len(self.lines)
        head = re.match(r"^(\w+)(?:\[(\d+)\])?$", parts[0])
        if head and len(parts) > 1:
            name, idx = head.group(1), head.group(2)
            hdr = re.compile(rf"^\s*\[\[?\s*{re.escape(name)}\s*\]\]?\s*(#.*)?$")
            hits = [i for i, line in enumerate(self.lines) if hdr.match(line)]
            k = int(idx) if idx is not None else 0
            if k < len(hits):
                start = hits[k]
                nxt = [i for i, line in enumerate(self.lines) if i > start and re.match(r"^\s*\[", line)]
                end = nxt[0] if nxt else len(self.lines)
        leaf = parts[-1].split("[")[0]
        pat = re.compile(rf"^\s*{re.escape(leaf)}\s*=|[{{,]\s*{re.escape(leaf)}\s*=")
        for i in range(start, end):
            if pat.search(self.lines[i]):
                return f":{i + 1}"
        return ""

    def fail(self, key: str, msg: str):
        raise BadInput(f"{self.where}{self._line(key)}: {key}: {msg}")

    def check_keys(self, table: dict, allowed: frozenset[str], prefix: str):
        for k in table:
            if k not in allowed:
                self.fail(f"{prefix}{k}", f"unknown key{did_you_mean(k, allowed)}; allowed keys here: "
                          f"{', '.join(sorted(allowed))}")

    # -- typed readers
    def num(self, table, key, prefix, default=None, lo=None, hi=None, positive=False):
        if key not in table:
            if default is None:
                self.fail(prefix + key, "missing; add it")
            return default
        v = table[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(prefix + key, f"must be a number, got {type(v).__name__} {v!r}")
        v = float(v)
        if not math.isfinite(v):
            self.fail(prefix + key, f"must be finite, got {v}")
        if positive and v <= 0:
            self.fail(prefix + key, f"must be > 0, got {v}")
        if lo is not None and v < lo:
            self.fail(prefix + key, f"must be >= {lo}, got {v}")
        if hi is not None and v > hi:
            self.fail(prefix + key, f"must be <= {hi}, got {v}")
        return v

    def int_(self, table, key, prefix, default=None, lo=None):
        if key not in table:
            if default is None:
                self.fail(prefix + key, "missing; add it")
            return default
        v = table[key]
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(prefix + key, f"must be an integer, got {v!r}")
        if lo is not None and v < lo:
            self.fail(prefix + key, f"must be >= {lo}, got {v}")
        return v

    def bool_(self, table, key, prefix, default: bool) -> bool:
        if key not in table:
            return default
        v = table[key]
        if not isinstance(v, bool):
            self.fail(prefix + key, f"must be true or false, got {v!r}")
        return v

    def str_(self, table, key, prefix, default=None, choices=None):
        if key not in table:
            if default is None and choices is None:
                self.fail(prefix + key, "missing; add it")
            return default
        v = table[key]
        if not isinstance(v, str):
            self.fail(prefix + key, f"must be a string, got {v!r}")
        if choices and v not in choices:
            self.fail(prefix + key, f"must be one of {', '.join(choices)}, got {v!r}")
        return v

    def vec(self, table, key, prefix, n, default=None):
        if key not in table:
            if default is None:
                self.fail(prefix + key, f"missing; add a list of {n} numbers")
            return default
        v = table[key]
        if not isinstance(v, list) or len(v) != n:
            self.fail(prefix + key, f"must be a list of {n} numbers, got {v!r}")
        out = []
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
                self.fail(prefix + key, f"element {i} must be a finite number, got {x!r}")
            out.append(float(x))
        return tuple(out)

    def table(self, doc, key, prefix="", default=None):
        v = doc.get(key, default if default is not None else {})
        if not isinstance(v, dict):
            self.fail(prefix + key, "must be a table")
        return v

    def array_of_tables(self, doc, key):
        v = doc.get(key, [])
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            self.fail(key, f"must be an array of tables ([[{key}]])")
        return v

    # -- sections
    def tag(self, t, prefix) -> Tag | None:
        if t is None:
            return None
        if not isinstance(t, dict):
            self.fail(prefix, "must be an inline table such as { id = 20, size = 0.10 }")
        p = prefix + "."
        self.check_keys(t, KEYS["tag"], p)
        return Tag(
            id=self.int_(t, "id", p, lo=0),
            size=self.num(t, "size", p, 0.10, positive=True),
            height=self.num(t, "height", p, 0.0, lo=0.0),
            offset=self.vec(t, "offset", p, 2, (0.0, 0.0)),
            yaw=self.num(t, "yaw", p, 0.0),
        )

    def scenario(self, doc: dict) -> Scenario:
        """Why: one pass, top to bottom, so the first problem in the file is the one reported."""
        self.check_keys(doc, KEYS[""], "")
        schema = self.int_(doc, "schema", "", SCHEMA)
        if schema != SCHEMA:
            self.fail("schema", f"unsupported schema {schema}; this Tailbot reads schema {SCHEMA}")
        name = self.str_(doc, "name", "", default=(self.path.stem if self.path else "scenario"))
        seed = self.int_(doc, "seed", "", 1, lo=0)
        arena = self.arena(self.table(doc, "arena"))
        camera = self.camera(self.table(doc, "camera"))
        markers = [self.marker(m, f"markers[{i}].") for i, m in enumerate(self.array_of_tables(doc, "markers"))]
        robots = [self.robot(r, f"robots[{i}].") for i, r in enumerate(self.array_of_tables(doc, "robots"))]
        objects = [self.object_(o, f"objects[{i}].") for i, o in enumerate(self.array_of_tables(doc, "objects"))]
        goals = [self.goal(g, f"goals[{i}].") for i, g in enumerate(self.array_of_tables(doc, "goals"))]
        self.check_placement(arena, robots, objects, goals)
        task = self.task(self.table(doc, "task"), objects, goals)
        planner = self.planner(self.table(doc, "planner"))
        hil = self.table(doc, "hil")
        return Scenario(
            name=name, arena=arena, robots=tuple(robots), objects=tuple(objects), goals=tuple(goals),
            task=task, planner=planner, camera=camera, markers=tuple(markers), seed=seed,
            hil=dict(hil), source=self.path, schema=schema,
        )

    def arena(self, a: dict) -> Arena:
        self.check_keys(a, KEYS["arena"], "arena.")
        size = self.vec(a, "size", "arena.", 2)
        if size[0] <= 0 or size[1] <= 0:
            self.fail("arena.size", f"must be positive, got {size}")
        obstacles = []
        for i, ob in enumerate(a.get("obstacles", [])):
            p = f"arena.obstacles[{i}]."
            if not isinstance(ob, dict):
                self.fail(p[:-1], "must be an inline table { polygon = [[x, y], ...] }")
            self.check_keys(ob, KEYS["arena.obstacles[]"], p)
            poly = ob.get("polygon")
            if not isinstance(poly, list) or len(poly) < 3:
                self.fail(p + "polygon", "must list at least 3 [x, y] vertices")
            pts = tuple(self.vec({"v": v}, "v", p + "polygon", 2) for v in poly)
            obstacles.append(Obstacle(pts))
        return Arena(size=size, obstacles=tuple(obstacles))

    def camera(self, c: dict) -> Camera:
        self.check_keys(c, KEYS["camera"], "camera.")
        calib = c.get("calibration")
        calib_path = None
        if calib is not None:
            if not isinstance(calib, str):
                self.fail("camera.calibration", "must be a file path string")
            calib_path = Path(calib)
            if not calib_path.is_absolute() and self.path is not None:
                calib_path = self.path.parent / calib_path
        res = self.vec(c, "resolution", "camera.", 2, (1920.0, 1080.0))
        return Camera(
            calibration=calib_path,
            height=self.num(c, "height", "camera.", 3.0, positive=True),
            resolution=(int(res[0]), int(res[1])),
            position=self.vec(c, "position", "camera.", 2, (0.0, 0.0)),
        )

    def marker(self, m: dict, p: str) -> Marker:
        self.check_keys(m, KEYS["markers[]"], p)
        return Marker(id=self.int_(m, "id", p, lo=0), position=self.vec(m, "position", p, 2),
                      size=self.num(m, "size", p, 0.10, positive=True), yaw=self.num(m, "yaw", p, 0.0))

    def robot(self, r: dict, p: str) -> Robot:
        self.check_keys(r, KEYS["robots[]"], p)
        tail_t = r.get("tail", {})
        if not isinstance(tail_t, dict):
            self.fail(p + "tail", "must be an inline table { length = 0.70, mass = 0.035 }")
        self.check_keys(tail_t, KEYS["robots[].tail"], p + "tail.")
        tail = Tail(
            length=self.num(tail_t, "length", p + "tail.", 0.70, positive=True),
            mass=self.num(tail_t, "mass", p + "tail.", 0.035, positive=True),
            links=self.int_(tail_t, "links", p + "tail.", 18, lo=2),
        )
        return Robot(id=self.str_(r, "id", p), pose=self.vec(r, "pose", p, 3), tail=tail,
                     tag=self.tag(r.get("tag"), p + "tag"), mass=self.num(r, "mass", p, 0.7, positive=True))

    def object_(self, o: dict, p: str) -> Object:
        self.check_keys(o, KEYS["objects[]"], p)
        labels = o.get("labels", [])
        if not isinstance(labels, list) or not all(isinstance(x, str) and x for x in labels):
            self.fail(p + "labels", "must be a list of label strings such as [\"PINK\", \"CYLINDER\"]")
        return Object(
            id=self.str_(o, "id", p),
            pose=self.vec(o, "pose", p, 3),
            shape=self.str_(o, "shape", p, "cylinder", choices=SHAPES),
            size=self.num(o, "size", p, 0.075, positive=True),
            mass=self.num(o, "mass", p, 0.030, positive=True),
            labels=tuple(labels),
            tag=self.tag(o.get("tag"), p + "tag"),
            mu=self.num(o, "mu", p, positive=True, hi=MAX_MU) if "mu" in o else None,
        )

    def goal(self, g: dict, p: str) -> Goal:
        self.check_keys(g, KEYS["goals[]"], p)
        heading = g.get("heading")
        return Goal(id=self.str_(g, "id", p), position=self.vec(g, "position", p, 2),
                    heading=None if heading is None else self.num(g, "heading", p),
                    radius=self.num(g, "radius", p, 0.30, positive=True))

    def check_placement(self, arena: Arena, robots: list[Robot], objects: list[Object], goals: list[Goal]) -> None:
        """Unique ids per kind; every robot, object and goal inside the arena."""
        for what, items in (("robots", robots), ("objects", objects), ("goals", goals)):
            seen: set[str] = set()
            for it in items:
                if it.id in seen:
                    self.fail(f"{what}.id", f"duplicate id {it.id!r}; ids must be unique")
                seen.add(it.id)
        for what, bodies in (("robots", robots), ("objects", objects)):
            for it in bodies:
                if not arena.contains(it.pose[0], it.pose[1]):
                    self.fail(f"{what}.pose", f"{it.id} at {it.pose[:2]} lies outside the arena {arena.size}")
        for g in goals:
            if not arena.contains(g.position[0], g.position[1]):
                self.fail("goals.position", f"goal {g.id} at {g.position} lies outside the arena {arena.size}; "
                          "move it inside")

    def task(self, t: dict, objects: list[Object], goals: list[Goal]) -> Task:
        self.check_keys(t, KEYS["task"], "task.")
        cap = t.get("capacity", {})
        if not isinstance(cap, dict):
            self.fail("task.capacity", "must be an inline table { single = 1, pair = 5 }")
        self.check_keys(cap, KEYS["task.capacity"], "task.capacity.")
        task = Task(
            kind=self.str_(t, "kind", "task.", "single", choices=("single", "multi")),
            object=self.str_(t, "object", "task.", None) if "object" in t else None,
            goal=self.str_(t, "goal", "task.", None) if "goal" in t else None,
            formula=self.str_(t, "formula", "task.", None) if "formula" in t else None,
            capacity_single=self.int_(cap, "single", "task.capacity.", 1, lo=1),
            capacity_pair=self.int_(cap, "pair", "task.capacity.", 5, lo=1),
            capacity_kind=self.str_(cap, "kind", "task.capacity.", "count", choices=("count", "mass")),
            combine=self.str_(t, "combine", "task.", "max", choices=("max", "sum")),
            mode=self.str_(t, "mode", "task.", "both", choices=("single", "pair", "both")),
        )
        if task.kind != "single":
            if task.formula is None:
                self.fail("task.formula", "a multi-object task needs a goal formula, e.g. \"forall o. AT(o, g1)\"")
            return task
        ids_o = {o.id for o in objects}
        ids_g = {g.id for g in goals}
        if task.object is None and len(objects) == 1:
            task = _replace(task, object=objects[0].id)
        if task.goal is None and len(goals) == 1:
            task = _replace(task, goal=goals[0].id)
        if task.object not in ids_o:
            self.fail("task.object", f"names object {task.object!r}, not in [[objects]] ({', '.join(sorted(ids_o))})")
        if task.goal not in ids_g:
            self.fail("task.goal", f"names goal {task.goal!r}, not in [[goals]] ({', '.join(sorted(ids_g))})")
        return task

    def planner(self, pl: dict) -> PlannerSpec:
        self.check_keys(pl, KEYS["planner"], "planner.")
        prims = pl.get("primitives", list(PlannerSpec.primitives))
        if not isinstance(prims, list) or not prims or not all(isinstance(x, str) for x in prims):
            self.fail("planner.primitives", "must be a non-empty list of primitive names such as [\"U0\", \"U1\"]")
        pref = pl.get("preferences", {})
        if not isinstance(pref, dict):
            self.fail("planner.preferences", "must be an inline table { time = ..., accuracy = ..., safety = ... }")
        self.check_keys(pref, KEYS["planner.preferences"], "planner.preferences.")
        for k in pref:
            self.num(pref, k, "planner.preferences.", lo=0.0)
        try:
            prefs = complete_preferences(pref, "planner.preferences") if pref else Preferences()
        except BadInput as exc:
            self.fail("planner.preferences", str(exc).removeprefix("planner.preferences: "))
        return PlannerSpec(
            variant=self.str_(pl, "variant", "planner.", PlannerSpec.variant, choices=VARIANTS),
            primitives=tuple(prims),
            preferences=prefs,
            nodes=self.int_(pl, "nodes", "planner.", PlannerSpec.nodes, lo=1),
            particles=self.int_(pl, "particles", "planner.", PlannerSpec.particles, lo=1),
            model=self.str_(pl, "model", "planner.", PlannerSpec.model),
            replan_threshold=self.num(pl, "replan_threshold", "planner.", PlannerSpec.replan_threshold, positive=True),
            goal_term=self.str_(pl, "goal_term", "planner.", PlannerSpec.goal_term, choices=GOAL_TERMS),
            wall_slide=self.bool_(pl, "wall_slide", "planner.", PlannerSpec.wall_slide),
        )


def did_you_mean(word: str, known) -> str:
    """" (did you mean 'mu_object'?)" for a near miss among `known`, else ""."""
    import difflib

    close = difflib.get_close_matches(word, sorted(known), n=1, cutoff=0.75)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _replace(obj, **kw):
    from dataclasses import replace

    return replace(obj, **kw)

"""The semantic pass over a parsed scenario: what `plan`, `sim`, `run` and `track` would reject later.

Why: `tailbot scenarios FILE` saying "valid" must mean every later step accepts the file. The
structural parser (scenario.py) checks keys and types one table at a time; this pass checks what
needs the whole file or another component's rules: ids unique across robots, objects and goals,
tag ids unique across markers, robots and objects, every body inside the walls and clear of
obstacles and of each other at the start, the goal formula (MOCCT's parser), the planner's model
file and primitives, and the `[hil]` tables (the HIL's own physics, radio, fault and camera
readers, through HOOKS: hil/scenario_checks.py). Every error names the file, the line, the key
and the fix (a BadInput).

Two cars whose start footprints overlap are refused like an object on a car, including cars given the
*same* pose: the HIL (and a lab floor) cannot stack car bodies. A start the dissertation gives as a
spot ("four robots at g1", scenario 3) is written as a depot: the cars parked side by side in a row
centred on the spot (`depot_poses`), which the error for a pile suggests.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Sequence

from groundstation.errors import BadInput
from groundstation.geometry import Point
from groundstation.scenario_types import Scenario

Hook = Callable[[Scenario, "Locator"], None]

# Checks of tables other layers own, registered by them (the core must not import the HIL; see
# hil/scenario_checks.py, registered when `hil` is imported, and so by every `tailbot` command).
HOOKS: list[Hook] = []
# A depot row: car centres this far apart, side by side (two lock radii, 0.233 m: a car leaving the row
# at steering lock clears its neighbour; the issue-33 trials drove off a row 0.45 m apart).
DEPOT_SPACING = 0.47
# The start footprint of a car, (length, width) in m; the HIL replaces it with its [hil.physics] values.
CAR_SIZE: list[Callable[[Scenario], tuple[float, float]]] = [lambda sc: (0.22, 0.13)]


def register(hook: Hook | None = None, car_size: Callable[[Scenario], tuple[float, float]] | None = None) -> None:
    """Add a check run after the core ones, and/or set the car footprint provider (idempotent)."""
    if hook is not None and hook not in HOOKS:
        HOOKS.append(hook)
    if car_size is not None:
        CAR_SIZE[0] = car_size


class Locator:
    """file:line of a dotted key such as `objects[1].pose` or `hil.physics.mu_object` in the TOML text."""

    def __init__(self, text: str, where: str) -> None:
        self.lines = text.splitlines()
        self.where = where

    def _section(self, name: str, index: int) -> tuple[int, int] | None:
        hdr = re.compile(rf"^\s*\[\[?\s*{re.escape(name)}\s*\]\]?\s*(#.*)?$")
        hits = [i for i, line in enumerate(self.lines) if hdr.match(line)]
        if index >= len(hits):
            return None
        start = hits[index]
        nxt = [i for i in range(start + 1, len(self.lines)) if re.match(r"^\s*\[", self.lines[i])]
        return start, nxt[0] if nxt else len(self.lines)

    def line(self, key: str) -> int | None:
        parts = key.split(".")
        span: tuple[int, int] | None = None
        rest = parts
        for n in range(len(parts), 0, -1):             # the longest table header that exists: [hil.physics]
            m = re.fullmatch(r"(.+?)(?:\[(\d+)\])?", ".".join(parts[:n]))
            assert m is not None
            span = self._section(m.group(1), int(m.group(2) or 0))
            if span is not None:
                rest = parts[n:]
                break
        start, end = span if span is not None else (0, len(self.lines))
        for leaf in reversed(rest):                    # the leaf key, else its inline-table parent
            pat = re.compile(rf"^\s*{re.escape(leaf.split('[')[0])}\s*=|[{{,]\s*{re.escape(leaf.split('[')[0])}\s*=")
            for i in range(start, end):
                if pat.search(self.lines[i]):
                    return i + 1
        return start + 1 if span is not None else None

    def fail(self, key: str, msg: str) -> BadInput:
        n = self.line(key)
        return BadInput(f"{self.where}{f':{n}' if n else ''}: {key}: {msg}")


def check_scenario(sc: Scenario, text: str | None = None) -> Scenario:
    """Raise BadInput for the first semantic problem of `sc` (parsed from `text`); returns sc."""
    if text is None:
        text = sc.source.read_text(encoding="utf-8") if sc.source is not None and sc.source.is_file() else ""
    loc = Locator(text, str(sc.source) if sc.source else "<scenario>")
    _ids(sc, loc)
    _tags(sc, loc)
    _placement(sc, loc)
    _task(sc, loc)
    _planner(sc, loc)
    for hook in HOOKS:
        hook(sc, loc)
    return sc


# ------------------------------------------------------------------------------------------ ids


def _ids(sc: Scenario, loc: Locator) -> None:
    owner: dict[str, str] = {}
    for what, items in (("robots", sc.robots), ("objects", sc.objects), ("goals", sc.goals)):
        for i, it in enumerate(items):
            key = f"{what}[{i}].id"
            if it.id in owner:
                raise loc.fail(key, f"id {it.id!r} is already used by {owner[it.id]}; robot, object and goal ids "
                                    "share one namespace (formulas, --link and JSON name them): rename one")
            owner[it.id] = key.removesuffix(".id")


def _tags(sc: Scenario, loc: Locator) -> None:
    owner: dict[int, str] = {}
    entries: list[tuple[int, str]] = [(m.id, f"markers[{i}].id") for i, m in enumerate(sc.markers)]
    entries += [(r.tag.id, f"robots[{i}].tag.id") for i, r in enumerate(sc.robots) if r.tag is not None]
    entries += [(o.tag.id, f"objects[{i}].tag.id") for i, o in enumerate(sc.objects) if o.tag is not None]
    for tag_id, key in entries:
        if tag_id in owner:
            raise loc.fail(key, f"tag id {tag_id} is already used by {owner[tag_id]}; the tracker could not tell "
                                "them apart: give every marker and entity its own AprilTag id")
        owner[tag_id] = key


# ------------------------------------------------------------------------------------- placement


def _car_corners(pose: Sequence[float], length: float, width: float) -> list[Point]:
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    return [(x + c * dx - s * dy, y + s * dx + c * dy)
            for dx, dy in ((length / 2, width / 2), (-length / 2, width / 2),
                           (-length / 2, -width / 2), (length / 2, -width / 2))]


def _seg_dist(p: Point, a: Point, b: Point) -> float:
    ax, ay = b[0] - a[0], b[1] - a[1]
    L2 = ax * ax + ay * ay
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay) / L2))
    return math.hypot(p[0] - a[0] - t * ax, p[1] - a[1] - t * ay)


def _inside(p: Point, poly: Sequence[Point]) -> bool:
    """Even-odd rule: is p inside the simple polygon?"""
    x, y = p
    inside = False
    for (x1, y1), (x2, y2) in zip(poly, [*poly[1:], poly[0]], strict=True):
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def _edges(poly: Sequence[Point]) -> Iterable[tuple[Point, Point]]:
    return zip(poly, [*poly[1:], poly[0]], strict=True)


def _cross(a: Point, b: Point, c: Point, d: Point) -> bool:
    def orient(p: Point, q: Point, r: Point) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    return (orient(a, b, c) * orient(a, b, d) < 0) and (orient(c, d, a) * orient(c, d, b) < 0)


def _convex(poly: Sequence[Point]) -> bool:
    turns = [(b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
             for a, b, c in zip(poly, [*poly[1:], poly[0]], [*poly[2:], *poly[:2]], strict=True)]
    return all(t >= -1e-12 for t in turns) or all(t <= 1e-12 for t in turns)


def _separated(p: Sequence[Point], q: Sequence[Point]) -> bool:
    """Separating-axis test for two convex polygons (touching counts as apart)."""
    for poly in (p, q):
        for a, b in _edges(poly):
            nx, ny = a[1] - b[1], b[0] - a[0]
            pa = [nx * x + ny * y for x, y in p]
            qa = [nx * x + ny * y for x, y in q]
            if max(pa) <= min(qa) + 1e-12 or max(qa) <= min(pa) + 1e-12:
                return True
    return False


def _polys_overlap(p: Sequence[Point], q: Sequence[Point]) -> bool:
    if _convex(p) and _convex(q):      # cars: exact, also for side-by-side cars whose edges only touch-cross
        return not _separated(p, q)
    if any(_cross(a, b, c, d) for a, b in _edges(p) for c, d in _edges(q)):
        return True
    return _inside(p[0], q) or _inside(q[0], p)


def _disc_poly(c: Point, r: float, poly: Sequence[Point]) -> bool:
    return _inside(c, poly) or min(_seg_dist(c, a, b) for a, b in _edges(poly)) < r


def depot_poses(spot: Point, n: int, spacing: float = DEPOT_SPACING) -> list[tuple[float, float, float]]:
    """Where a lab parks `n` cars that start "at" `spot`: side by side in one row centred on it, every car
    facing the arena centre (the work lies that way; their tails trail straight back, parallel),
    `spacing` apart. Facing +x when the spot is the centre."""
    x, y = spot
    th = math.atan2(-y, -x) + 0.0 if math.hypot(x, y) > 1e-9 else 0.0   # + 0.0: no -0
    ux, uy = -math.sin(th), math.cos(th)               # the row runs across the heading
    return [(round(x + (k - (n - 1) / 2) * spacing * ux, 3), round(y + (k - (n - 1) / 2) * spacing * uy, 3),
             round(th, 4) + 0.0) for k in range(n)]


def _pile_fix(sc: Scenario, spot: Point) -> str:
    """The depot layout for the robots standing on `spot`, as TOML lines (the error's fix)."""
    on = [(i, r) for i, r in enumerate(sc.robots) if math.dist(r.pose[:2], spot) < 1e-6]
    poses = depot_poses(spot, len(on))
    rows = ", ".join(f"robots[{i}].pose = [{p[0]:g}, {p[1]:g}, {p[2]:g}]" for (i, _), p in zip(on, poses, strict=True))
    return (f"two cars cannot stand on one spot: park the {len(on)} cars at ({spot[0]:g}, {spot[1]:g}) in a depot "
            f"row ({DEPOT_SPACING:g} m apart, facing the arena centre): {rows}")


class _Body:
    """A start footprint: a car rectangle or an object disc (polygons by their circumradius)."""

    def __init__(self, key: str, label: str, centre: Point, radius: float = 0.0,
                 poly: list[Point] | None = None) -> None:
        self.key, self.label, self.centre, self.radius, self.poly = key, label, centre, radius, poly

    def points(self) -> list[Point]:
        if self.poly is not None:
            return self.poly
        x, y = self.centre
        return [(x + self.radius * math.cos(a), y + self.radius * math.sin(a))
                for a in (k * math.pi / 8 for k in range(16))]

    def overlaps(self, other: _Body) -> bool:
        if self.poly is None and other.poly is None:
            return math.dist(self.centre, other.centre) < self.radius + other.radius
        if self.poly is not None and other.poly is not None:
            return _polys_overlap(self.poly, other.poly)
        disc, rect = (self, other) if self.poly is None else (other, self)
        assert rect.poly is not None
        return _disc_poly(disc.centre, disc.radius, rect.poly)

    def hits(self, poly: Sequence[Point]) -> bool:
        if self.poly is None:
            return _disc_poly(self.centre, self.radius, poly)
        return _polys_overlap(self.poly, poly)


def _placement(sc: Scenario, loc: Locator) -> None:
    length, width = CAR_SIZE[0](sc)
    bodies = [_Body(f"robots[{i}].pose", f"robot {r.id}", r.pose[:2], poly=_car_corners(r.pose, length, width))
              for i, r in enumerate(sc.robots)]
    bodies += [_Body(f"objects[{i}].pose", f"object {o.id}", o.pose[:2], radius=o.size)
               for i, o in enumerate(sc.objects)]
    hw, hh = sc.arena.size[0] / 2, sc.arena.size[1] / 2
    for b in bodies:
        if any(abs(x) > hw or abs(y) > hh for x, y in b.points()):
            raise loc.fail(b.key, f"{b.label} at ({b.centre[0]:g}, {b.centre[1]:g}) crosses the arena wall "
                                  f"(arena {sc.arena.size[0]:g} x {sc.arena.size[1]:g} m centred on 0, 0); "
                                  "move it inside")
        for k, ob in enumerate(sc.arena.obstacles):
            if b.hits(ob.polygon):
                raise loc.fail(b.key, f"{b.label} at ({b.centre[0]:g}, {b.centre[1]:g}) overlaps "
                                      f"arena.obstacles[{k}]; move it clear of the obstacle")
    for i, a in enumerate(bodies):
        for b in bodies[i + 1:]:
            if a.poly is not None and b.poly is not None and math.dist(a.centre, b.centre) < 1e-6:
                raise loc.fail(b.key, f"{b.label} at ({b.centre[0]:g}, {b.centre[1]:g}) has the start pose of "
                                      f"{a.label}; {_pile_fix(sc, a.centre)}")
            if a.overlaps(b):
                raise loc.fail(b.key, f"{b.label} at ({b.centre[0]:g}, {b.centre[1]:g}) overlaps {a.label} at "
                                      f"({a.centre[0]:g}, {a.centre[1]:g}) at the start; move one of them apart")
    for i, g in enumerate(sc.goals):
        for k, ob in enumerate(sc.arena.obstacles):
            if _inside(g.position, ob.polygon):
                raise loc.fail(f"goals[{i}].position", f"goal {g.id} at {g.position} lies inside "
                                                       f"arena.obstacles[{k}]; no object can reach it: move it")
    for i, m in enumerate(sc.markers):
        if not sc.arena.contains(m.position[0], m.position[1]):
            raise loc.fail(f"markers[{i}].position", f"marker {m.id} at {m.position} lies outside the arena "
                                                     f"{sc.arena.size}; floor markers must be inside it")


# ------------------------------------------------------------------------------------- task, planner


def _task(sc: Scenario, loc: Locator) -> None:
    t = sc.task
    if t.kind == "single":
        if t.formula is not None:
            raise loc.fail("task.formula", "a single-object task uses task.object and task.goal, not a formula; "
                                           "remove it or set task.kind = \"multi\"")
        return
    from groundstation.mocct.formula import parse_formula

    try:
        parse_formula(t.formula or "", {o.id: o.labels for o in sc.objects}, tuple(g.id for g in sc.goals))
    except BadInput as exc:
        raise loc.fail("task.formula", f"{' '.join(str(exc).split())}; see docs/goal-formulas.md") from None


def check_hook_tails(sc: Scenario, text: str | None = None) -> None:
    """Before a multi-object task is *executed* (`sim`, `run`): if one car may tow alone, its tail must be
    long enough for the hook to buckle round an object; raises BadInput naming the key and the fix.

    Why: the count capacity C1 >= 1 promises single TRANSFERs, and a tail shorter than the object's
    perimeter plus the car's reach (eq 4.14 with the measured d_r, recipes.HOOK_REACH) only circles the
    object: every such transfer times out in the HIL (issue 33: paper_f3 with 0.5 m tails). Planning
    alone (`tailbot plan multi`, the dissertation's L = 0.5 m random family) is not refused."""
    if text is None:
        text = sc.source.read_text(encoding="utf-8") if sc.source is not None and sc.source.is_file() else ""
    loc = Locator(text, str(sc.source) if sc.source else "<scenario>")
    t = sc.task
    if t.kind != "multi" or t.mode == "pair" or not sc.objects or t.capacity_kind == "mass":
        return
    from groundstation.mocct.recipes import HOOK_REACH, hook_min_tail, shape_perimeter

    big = max(sc.objects, key=lambda o: shape_perimeter(o.shape, o.size))
    perim = shape_perimeter(big.shape, big.size)
    need = hook_min_tail(perim)
    for i, r in enumerate(sc.robots):
        if r.tail.length < need - 1e-9:
            raise loc.fail(f"robots[{i}].tail.length",
                           f"robot {r.id}'s {r.tail.length:g} m tail cannot hook object {big.id} alone: the hook "
                           f"needs its perimeter {perim:.2f} m plus {HOOK_REACH:g} m the car's body keeps off it "
                           f"(eq 4.14 with d_r measured in the HIL, calibration/README.md \"Tow per tail length\"); "
                           f"make the tail at least {need:.2f} m, or set task.mode = \"pair\" (a docked pair joins "
                           "both tails)")


def _planner(sc: Scenario, loc: Locator) -> None:
    from groundstation.planning.models import load_model

    try:
        model = load_model(sc.planner.model)
    except BadInput as exc:
        raise loc.fail("planner.model", " ".join(str(exc).split())) from None
    for name in sc.planner.primitives:
        if name not in model.primitives:
            raise loc.fail("planner.primitives", f"primitive {name!r} is not in model {sc.planner.model!r} "
                                                 f"(it has {', '.join(model.primitives)}); remove it or pick "
                                                 "another planner.model")



"""The MOCCT problem (Kim 2017, §4.2): sites, robots, capacities, costs and feasibility.

Sites are the objects' start positions, the robots' start positions and the goals (the set 𝒳).
Costs are Euclidean path lengths in metres (straight segments between sites; no Dubins
curvature): a transfer whose segment crosses an obstacle is removed, as is one whose working
boundary (§4.6.1: a disc of `working_radius` around the site, or the skimmed hull grown by it)
holds an obstacle or an object that is not part of the load.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from groundstation.errors import BadInput
from groundstation.mocct import geometry as geo
from groundstation.mocct.capacity import bundle_perimeter, tail_guideline
from groundstation.mocct.formula import Formula, parse_formula
from groundstation.mocct.goals import GoalOracle
from groundstation.scenario import Scenario

MODES = ("single", "pair", "both")


@dataclass(frozen=True)
class Options:
    """Cost and geometry constants (metres of equivalent path length) — why: DOCK and SPLIT take time."""

    dock_cost: float | None = None  # default: half a tail length (second robot crosses the first tail)
    split_cost: float | None = None  # default: one tail length (drive away until the tails part)
    working_radius: float | None = None  # default: max(0.15, L / 2π) — the hook's winding circle
    symmetric: bool | None = None  # treat robots as interchangeable (default: when all are identical)
    ons_weight: float = 1.5  # ONS: f = g + w·h (1.0 = closer to optimal, slower on large instances)
    staging: bool = False  # also allow transfers to other objects' start sites (the dissertation's X_j ∈ 𝒳)


@dataclass
class Problem:
    """Everything the search needs, precomputed once per scenario."""

    objects: tuple[str, ...]
    robots: tuple[str, ...]
    goals: tuple[str, ...]
    site_ids: tuple[str, ...]
    pos: np.ndarray  # (sites, 2)
    D: np.ndarray  # site-to-site Euclidean distances
    blocked: np.ndarray  # site-to-site segment crosses an obstacle
    tail: tuple[float, ...]
    tail_mass: tuple[float, ...]
    robot_mass: tuple[float, ...]
    obj_mass: tuple[float, ...]
    obj_size: tuple[float, ...]
    c1: int
    c2: int
    capacity_kind: str
    combine: str
    mode: str
    formula: Formula
    oracle: GoalOracle
    obstacles: tuple[tuple[tuple[float, float], ...], ...]
    dock_cost: float
    split_cost: float
    working_radius: float
    symmetric: bool
    arena_size: tuple[float, float]
    staging: bool = False
    _c1_cache: dict = field(default_factory=dict)
    _c2_cache: dict = field(default_factory=dict)
    _clear_cache: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.objects)

    @property
    def m(self) -> int:
        return len(self.robots)

    def goal_site(self, k: int) -> int:
        return self.n + self.m + k

    def is_goal(self, site: int) -> bool:
        return site >= self.n + self.m

    def destinations(self) -> list[int]:
        """Sites a bundle may be towed to: the goals, plus object start sites when staging."""
        goals = [self.goal_site(k) for k in range(len(self.goals))]
        return goals + list(range(self.n)) if self.staging else goals

    def positions(self) -> dict[str, tuple[float, float]]:
        return {s: (float(self.pos[i, 0]), float(self.pos[i, 1])) for i, s in enumerate(self.site_ids)}

    # -- capacities ------------------------------------------------------------------------
    def members(self, mask: int) -> list[int]:
        return [i for i in range(self.n) if mask >> i & 1]

    def can_single(self, robot: int, mask: int) -> bool:
        """C1(r, O_p)."""
        key = (robot, mask)
        hit = self._c1_cache.get(key)
        if hit is None:
            if self.capacity_kind == "count":
                hit = mask.bit_count() <= self.c1
            else:
                objs = self.members(mask)
                hit = tail_guideline(
                    (self.tail[robot],), (self.tail_mass[robot],), (self.robot_mass[robot],),
                    sum(self.obj_mass[i] for i in objs), bundle_perimeter([self.obj_size[i] for i in objs]),
                ).ok
            self._c1_cache[key] = hit
        return hit

    def can_pair(self, a: int, b: int, mask: int, hull: float) -> bool:
        """C2(r_a, r_b, O_p); `hull` is the perimeter of the skimmed sites."""
        key = (min(a, b), max(a, b), mask, round(hull, 6))
        hit = self._c2_cache.get(key)
        if hit is None:
            if self.capacity_kind == "count":
                hit = mask.bit_count() <= self.c2
            else:
                objs = self.members(mask)
                hit = tail_guideline(
                    (self.tail[a], self.tail[b]), (self.tail_mass[a], self.tail_mass[b]),
                    (self.robot_mass[a], self.robot_mass[b]), sum(self.obj_mass[i] for i in objs),
                    bundle_perimeter([self.obj_size[i] for i in objs], hull),
                ).ok
            self._c2_cache[key] = hit
        return hit

    def max_load(self) -> int:
        """Largest object count any unit may tow (count capacities), used to mark stuck bundles."""
        if self.capacity_kind == "count":
            return max(self.c1 if self.mode != "pair" else 0, self.c2 if self.mode != "single" and self.m >= 2 else 0)
        return self.n

    # -- geometry --------------------------------------------------------------------------
    def working_clear(self, sites: tuple[int, ...], others: list[int]) -> bool:
        """§4.6.1: the working boundary around the load holds no obstacle and no other bundle."""
        key = (sites, tuple(others))
        hit = self._clear_cache.get(key)
        if hit is None:
            hit = self._clear_cache[key] = self._working_clear(sites, others)
        return hit

    def _working_clear(self, sites: tuple[int, ...], others: list[int]) -> bool:
        pts = [(float(self.pos[s, 0]), float(self.pos[s, 1])) for s in sites]
        region = pts if len(pts) == 1 else geo.hull_polygon(pts)
        w = self.working_radius
        for p in others:
            if geo.region_distance(tuple(self.pos[p]), region) < w:
                return False
        for poly in self.obstacles:
            if len(region) == 1:
                if geo.disc_hits_polygon(region[0], w, poly):
                    return False
            elif any(geo.disc_hits_polygon(v, w, poly) for v in region) or any(
                geo.segment_hits_polygon(region[i], region[(i + 1) % len(region)], poly, w)
                for i in range(len(region))
            ):
                return False
        return True


def build_problem(sc: Scenario, mode: str | None = None, options: Options | None = None) -> Problem:
    """Validate a multi-object scenario and precompute sites, distances and the goal oracle."""
    opts = options or Options()
    task = sc.task
    if task.kind != "multi" or not task.formula:
        raise BadInput(f"scenario {sc.name!r}: task.kind must be \"multi\" with a task.formula for `plan multi`")
    mode = mode or task.mode
    if mode not in MODES:
        raise BadInput(f"mode {mode!r} unknown; use one of {', '.join(MODES)}")
    if not sc.robots:
        raise BadInput(f"scenario {sc.name!r} has no [[robots]]; add at least one")
    if not sc.goals:
        raise BadInput(f"scenario {sc.name!r} has no [[goals]]; add at least one")
    if mode == "pair" and len(sc.robots) < 2:
        raise BadInput("mode \"pair\" needs at least two robots; use --mode single")
    if len(sc.objects) > 62:
        raise BadInput("at most 62 objects per MOCCT task")
    ids = [o.id for o in sc.objects] + [r.id for r in sc.robots] + [g.id for g in sc.goals]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise BadInput(f"ids {dup} are shared by objects/robots/goals; site ids must be unique — rename them")
    formula = parse_formula(task.formula, {o.id: o.labels for o in sc.objects}, tuple(g.id for g in sc.goals))
    oracle = GoalOracle(formula)
    if not oracle.initially_satisfiable():
        raise BadInput(f"formula {task.formula!r} cannot be satisfied by any arrangement of the "
                       f"{len(sc.objects)} objects over goals {', '.join(formula.goals)}; fix the formula")
    pos = np.array([o.pose[:2] for o in sc.objects] + [r.pose[:2] for r in sc.robots]
                   + [g.position for g in sc.goals], dtype=float).reshape(-1, 2)
    D = np.sqrt(((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1))
    obstacles = tuple(ob.polygon for ob in sc.arena.obstacles)
    S = len(pos)
    blocked = np.zeros((S, S), dtype=bool)
    for i in range(S):
        for j in range(i + 1, S):
            hit = any(geo.segment_hits_polygon(tuple(pos[i]), tuple(pos[j]), poly) for poly in obstacles)
            blocked[i, j] = blocked[j, i] = hit
    tails = tuple(r.tail.length for r in sc.robots)
    L = min(tails)
    ident = len({(r.tail.length, r.tail.mass, r.mass) for r in sc.robots}) == 1
    return Problem(
        objects=tuple(o.id for o in sc.objects), robots=tuple(r.id for r in sc.robots),
        goals=tuple(g.id for g in sc.goals), site_ids=tuple(ids), pos=pos, D=D, blocked=blocked,
        tail=tails, tail_mass=tuple(r.tail.mass for r in sc.robots), robot_mass=tuple(r.mass for r in sc.robots),
        obj_mass=tuple(o.mass for o in sc.objects), obj_size=tuple(o.size for o in sc.objects),
        c1=task.capacity_single, c2=task.capacity_pair, capacity_kind=task.capacity_kind,
        combine=task.combine, mode=mode, formula=formula, oracle=oracle, obstacles=obstacles,
        dock_cost=opts.dock_cost if opts.dock_cost is not None else 0.5 * L,
        split_cost=opts.split_cost if opts.split_cost is not None else L,
        working_radius=opts.working_radius if opts.working_radius is not None else max(0.15, L / (2 * np.pi)),
        symmetric=ident if opts.symmetric is None else opts.symmetric,
        arena_size=sc.arena.size,
        staging=opts.staging,
    )

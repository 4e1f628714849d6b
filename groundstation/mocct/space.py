"""The MOCCT state space (Kim 2017, §4.4) shared by every algorithm: states, joint steps, heuristics.

The algorithms that search it are in search.py; ONS's greedy step builder in ons.py.

A state maps every object to a site (objects at one site form a bundle) and every robot to a site
and a partner.  One joint step activates disjoint units (a solo robot, or a pair) that each run
π(r, X_i, X_j) = [SPLIT|DOCK, TRANSIT, TRANSFER]; idle robots stay put.  A unit's cost J is the
length it drives; COMBINE (max | sum) aggregates the units of a step (eq 4.2).

Heuristics (h, metres):
- `h_must` (admissible, cheap, at generation): max over objects that *must* leave their site in
  every satisfying arrangement of the root (z3) and have not moved yet, of
  w(o) = min_r d(robot, site) + min_g d(site, g≠site).  The unit that first moves the object drives
  at least that far (skimming: hull perimeter >= 2 d(base, x) plus the triangle inequality), and
  with max or sum COMBINE a step costs at least one unit's J.
- `h_tow` (admissible, cheap): Σ over the same objects of min_g d(site, g) / (C·m) for max COMBINE
  (/ C for sum).  A unit towing k <= C objects drives >= Σ_i d(o_i, g)/k (each d(o_i, g) <=
  d(base, g) + perimeter/2), and a step costs >= the mean of its <= m units' costs.
  `h_cheap` = max(h_must, h_tow).
- `h_bottleneck` (admissible, z3, applied when a node is popped): min over arrangements that
  satisfy F and respect the node's bundles of max w(o) over the objects that leave their place.
  It dominates h_must and is informative for counting formulas (F2, F3) where no single object
  must move.
ONS (§4.4.2) restricts the successors: only the largest skimming prefix per base that keeps F
satisfiable, a committed target arrangement (plan.py), and no idle robot when a step can keep all
robots busy while there are at least as many bundles as units.  Above JOINT_CAP joint evaluations
per node its steps come from a polynomial greedy builder (`ons.greedy_steps`), and `best_first`'s
`dive_after` turns the weighted A* into a greedy dive after a budget linear in n + m.  Its plans
are valid in the full model, so their cost is >= the optimum.
- `h_dissertation` (NOT admissible): Σ over objects still at their start of min_g d(o, g) (§4.4.1);
  it overestimates when one pair skims several objects or when an object need not move.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from groundstation.mocct import geometry as geo
from groundstation.mocct.assign import assign, assign_small
from groundstation.mocct.formula import START
from groundstation.mocct.goals import Layout
from groundstation.mocct.model import Problem
from groundstation.mocct.ons import greedy_steps

INF = math.inf
JOINT_CAP = 3000  # ONS: joint-step evaluations per node before the greedy step builder takes over

RobotState = tuple[int, int]  # (site, partner robot index or -1)


@dataclass(frozen=True)
class State:
    locs: tuple[int, ...]  # site index per object
    robots: tuple[RobotState, ...]


@dataclass(frozen=True)
class UnitMove:
    """One unit's π in a joint step (site indices)."""

    robots: tuple[int, ...]
    starts: tuple[int, ...]  # robot sites before the step
    partners: tuple[int, ...]  # partners before the step
    sources: tuple[int, ...]  # skimmed sites; sources[0] is the base
    goal: int
    cost: float
    mask: int = 0  # objects carried (bit i = object i)

class SearchLimit(RuntimeError):
    """The time or expansion budget ran out before a plan was found."""

    def __init__(self, msg: str, expanded: int = 0, bound: float = 0.0):
        super().__init__(msg)
        self.expanded = expanded
        self.bound = bound  # a lower bound on the optimal cost (min f in the open list)

def _unit_sets(m: int, mode: str) -> list[tuple[tuple[int, ...], tuple[tuple[int, int], ...]]]:
    """Every non-empty set of disjoint active units (solos, pairs) allowed by `mode`."""
    out = []

    def rec(i: int, solos: tuple, pairs: tuple, used: frozenset):
        if i == m:
            if solos or pairs:
                out.append((solos, pairs))
            return
        if i in used:
            rec(i + 1, solos, pairs, used)
            return
        rec(i + 1, solos, pairs, used)  # idle
        if mode in ("single", "both"):
            rec(i + 1, solos + (i,), pairs, used | {i})
        if mode in ("pair", "both"):
            for j in range(i + 1, m):
                if j not in used:
                    rec(i + 1, solos, pairs + ((i, j),), used | {i, j})

    rec(0, (), (), frozenset())
    return out

@dataclass
class Space:
    """Successor generator shared by all algorithms (`ons` restricts skimming to maximal sets)."""

    P: Problem
    ons: bool = False
    target: tuple[int, ...] | None = None  # commit to this final site per object (ONS)
    joint_cap: int = JOINT_CAP  # ONS: above this many joint evaluations per node, build steps greedily
    _root_must: frozenset = field(init=False)
    generated: int = 0
    greedy_nodes: int = 0  # ONS nodes expanded with the greedy (polynomial) step builder
    deadline: float | None = None  # perf_counter time at which expansion raises SearchLimit
    heartbeat: Callable[[], None] | None = None  # called at the deadline checkpoints of a long expansion
    _base_cache: dict = field(default_factory=dict)
    _h_cache: dict = field(default_factory=dict)
    _grp_cache: dict = field(default_factory=dict)
    _unit_sets: list | None = None
    _cap: int = 1

    @property
    def unit_sets(self) -> list:
        """Every set of disjoint units (exponential in m: built only when a full enumeration is asked for)."""
        if self._unit_sets is None:
            self._unit_sets = _unit_sets(self.P.m, self.P.mode)
        return self._unit_sets

    def __post_init__(self) -> None:
        P = self.P
        if P.capacity_kind == "count":
            self._cap = max(P.c1 if P.mode != "pair" else 1, P.c2 if P.mode != "single" and P.m >= 2 else 1)
        else:
            self._cap = max(1, P.n)
        self._root_must = frozenset()
        self._root_must = self.must_move(self.root())

    # -- states ---------------------------------------------------------------------------
    def root(self) -> State:
        P = self.P
        return State(tuple(range(P.n)), tuple((P.n + r, -1) for r in range(P.m)))

    def goal_index(self, site: int) -> int:
        return site - self.P.n - self.P.m if self.P.is_goal(site) else START

    def loc_map(self, s: State) -> dict[str, int]:
        return {o: self.goal_index(site) for o, site in zip(self.P.objects, s.locs, strict=True)}

    def key(self, s: State) -> tuple:
        if not self.P.symmetric:
            return s
        solos = sorted(site for site, p in s.robots if p < 0)
        pairs = sorted(site for i, (site, p) in enumerate(s.robots) if p > i)
        return (s.locs, tuple(solos), tuple(pairs))

    def bundles(self, s: State) -> dict[int, int]:
        out: dict[int, int] = {}
        for i, site in enumerate(s.locs):
            out[site] = out.get(site, 0) | (1 << i)
        return out

    def movable(self, mask: int) -> bool:
        P = self.P
        if P.capacity_kind == "count":
            return mask.bit_count() <= P.max_load()
        single = P.mode != "pair" and any(P.can_single(r, mask) for r in range(P.m))
        pair = P.mode != "single" and any(
            P.can_pair(a, b, mask, 0.0) for a in range(P.m) for b in range(a + 1, P.m))
        return single or pair

    def layout(self, s: State) -> Layout:
        groups = []
        for site, mask in self.bundles(s).items():
            members = tuple(self.P.objects[i] for i in self.P.members(mask))
            at_goal = self.P.is_goal(site)
            if self.movable(mask):
                where: object = "goal" if at_goal else "start"
            else:
                where = ("fixed", self.goal_index(site))
            groups.append((members, where))
        return frozenset(groups)

    def alive(self, s: State) -> bool:
        return self.P.oracle.satisfiable(self.layout(s))

    def satisfied(self, s: State) -> bool:
        return self.P.formula.holds(self.loc_map(s))

    def must_move(self, s: State) -> frozenset[int]:
        names = self.P.oracle.must_move(self.layout(s), self.loc_map(s))
        return frozenset(self.P.objects.index(o) for o in names)

    def dive_key(self, s: State) -> float:
        """Greedy-dive order: objects still off their committed target (ONS), else the cheap h."""
        if self.target is not None:
            return float(sum(1 for a, b in zip(s.locs, self.target, strict=True) if a != b))
        return self.h_cheap(s)

    # -- heuristics -------------------------------------------------------------------------
    def h_cheap(self, s: State) -> float:
        """h_must using the root's must-move set (still valid for objects that have not moved)."""
        if self.target is not None:
            movers = [i for i in range(self.P.n) if s.locs[i] != self.target[i]]
            return max(self._h_for(s, movers), self._h_greedy(s, movers))
        return self._h_for(s, [i for i in self._root_must if s.locs[i] == i])

    def h_refined(self, s: State) -> float:
        """max(h_bottleneck, h_cheap); h_bottleneck = min over satisfying arrangements of the max
        per-object lower bound (z3)."""
        if self.target is not None:
            return self.h_cheap(s)
        return max(self._h_bottleneck(s), self.h_cheap(s))

    def _h_bottleneck(self, s: State) -> float:
        P = self.P
        key = (s.locs, tuple(sorted(site for site, _ in s.robots)))
        hit = self._h_cache.get(key)
        if hit is None:
            weight = {P.objects[i]: self._h_for(s, [i]) for i in range(P.n)}
            h = P.oracle.min_max_move(self.layout(s), self.loc_map(s), weight)
            hit = self._h_cache[key] = h if math.isfinite(h) else 0.0
        return hit

    def _h_for(self, s: State, objs: list[int]) -> float:
        if not objs:
            return 0.0
        P = self.P
        robot_sites = [site for site, _ in s.robots]
        gs = P.destinations()
        best = tow = 0.0
        for i in objs:
            site = s.locs[i]
            reach = min(P.D[r, site] for r in robot_sites)
            out = min((P.D[site, g] for g in gs if g != site), default=INF)
            best = max(best, reach + out)
            tow += out
        if len(objs) > 1:  # h_tow: the towing work shared by at most m units of capacity C each
            units = max(1, P.m if P.mode != "pair" else P.m // 2) if P.combine == "max" else 1
            best = max(best, tow / (self._cap * units))
        return best

    def _h_greedy(self, s: State, movers: list[int]) -> float:
        """ONS only (NOT admissible): round trips to the targets shared by the robots."""
        P = self.P
        if not movers:
            return 0.0
        units = max(1, P.m if P.mode != "pair" else P.m // 2) if P.combine == "max" else 1
        return sum(2 * P.D[s.locs[i], self.target[i]] for i in movers) / units

    def h_dissertation(self, s: State) -> float:
        P = self.P
        gs = [P.goal_site(k) for k in range(len(P.goals))]
        return float(sum(min(P.D[i, g] for g in gs) for i in range(P.n) if s.locs[i] == i))

    # -- successors ---------------------------------------------------------------------------
    def successors(self, s: State) -> Iterator[tuple[float, State, tuple[UnitMove, ...]]]:
        P = self.P
        bundles = self.bundles(s)
        sites = list(bundles)
        goals = P.destinations()
        solo_tasks: list[tuple[tuple[int, ...], int]] = []
        pair_tasks: list[tuple[tuple[int, ...], int]] = []
        if P.mode != "pair":
            for site in sites:
                if not P.working_clear((site,), [x for x in sites if x != site]):
                    continue
                for g in self._dests(site, bundles[site], goals):
                    if g != site and not P.blocked[site, g]:
                        solo_tasks.append(((site,), g))
        if P.mode != "single" and P.m >= 2:
            pair_tasks = self.pair_tasks(s, bundles, goals)
        if self.ons and self._enumeration_size(len(solo_tasks), len(pair_tasks)) > self.joint_cap:
            self.greedy_nodes += 1
            yield from greedy_steps(self, s, bundles, solo_tasks, pair_tasks)
            return
        seen_shapes: dict[tuple[int, int], list] = {}
        units = self._distinct_unit_sets(s)
        work = len({x for src, _ in solo_tasks + pair_tasks for x in src[:1]})
        if self.ons and work >= (P.m if P.mode != "pair" else P.m // 2):
            # opportunism: with a bundle for every unit, no robot idles
            spare = 1 if P.mode == "pair" and P.m % 2 else 0
            busy = [u for u in units if len(u[0]) + 2 * len(u[1]) >= P.m - spare]
            produced = False
            for child in self._expand_units(s, bundles, busy, solo_tasks, pair_tasks, seen_shapes):
                produced = True
                yield child
            if produced:
                return
        yield from self._expand_units(s, bundles, units, solo_tasks, pair_tasks, seen_shapes)

    def _enumeration_size(self, n_solo: int, n_pair: int) -> int:
        """Upper bound on the joint steps a full enumeration evaluates: Σ over unit-set shapes (a solos,
        b pairs) of (#unit sets of that shape) x C(solo tasks, a) x C(pair tasks, b)."""
        P = self.P
        m, total = P.m, 0
        for b in range((m // 2 if P.mode != "single" else 0) + 1):
            for a in range(0, (m - 2 * b if P.mode != "pair" else 0) + 1):
                if a + b == 0:
                    continue
                sets = math.factorial(m) // (math.factorial(a) * math.factorial(b) * 2 ** b
                                             * math.factorial(m - a - 2 * b))
                total += sets * math.comb(n_solo, a) * math.comb(n_pair, b)
                if total > self.joint_cap:
                    return total
        return total

    def apply(self, s: State, bundles, solos, pairs) -> tuple[float, State, tuple[UnitMove, ...]]:
        """The joint step running `solos` [(robot, task, cost)] and `pairs` [((a, b), task, cost, base)]."""
        P = self.P
        locs = list(s.locs)
        robots = list(s.robots)
        moves = []
        active: set[int] = set()
        for r, ((src,), g), c in solos:
            for i in P.members(bundles[src]):
                locs[i] = g
            moves.append(UnitMove((r,), (s.robots[r][0],), (s.robots[r][1],), (src,), g, float(c), bundles[src]))
            robots[r] = (g, -1)
            active.add(r)
        for (a, b), (grp, g), c, base in pairs:
            carried = 0
            for x in grp:
                carried |= bundles[x]
                for i in P.members(bundles[x]):
                    locs[i] = g
            order = (base,) + tuple(x for x in grp if x != base)
            moves.append(UnitMove((a, b), (s.robots[a][0], s.robots[b][0]),
                                  (s.robots[a][1], s.robots[b][1]), order, g, float(c), carried))
            robots[a] = (g, b)
            robots[b] = (g, a)
            active |= {a, b}
        for r, (site, partner) in enumerate(s.robots):
            if r not in active and partner >= 0 and partner in active:
                robots[r] = (site, -1)  # the partner left: tails were split
        costs = [mv.cost for mv in moves]
        step = max(costs) if P.combine == "max" else sum(costs)
        return step, State(tuple(locs), tuple(robots)), tuple(moves)

    def _expand_units(self, s, bundles, units, solo_tasks, pair_tasks, seen_shapes):
        for solos, pairs in units:
            shape = (len(solos), len(pairs))
            combos = seen_shapes.get(shape)
            if combos is None:
                if self.deadline is not None and time.perf_counter() > self.deadline:
                    raise SearchLimit("time limit reached while expanding a node")
                combos = list(self._combos(solo_tasks, pair_tasks, *shape, deadline=self.deadline,
                                           heartbeat=self.heartbeat))
                seen_shapes[shape] = combos
            if not combos:
                continue
            yield from self._joint(s, bundles, solos, pairs, combos)

    def _distinct_unit_sets(self, s: State):
        """Unit sets up to robot symmetry: robots with the same site and partner site are interchangeable."""
        if not self.P.symmetric:
            return self.unit_sets
        types = [(site, s.robots[p][0] if p >= 0 else -1) for site, p in s.robots]
        seen, out = set(), []
        for solos, pairs in self.unit_sets:
            active = set(solos).union(*pairs) if pairs else set(solos)
            idle = [r for r in range(self.P.m) if r not in active]
            sig = (
                tuple(sorted(types[r] for r in solos)),
                tuple(sorted((tuple(sorted((types[a], types[b]))), s.robots[a][1] == b) for a, b in pairs)),
                tuple(sorted((types[r], s.robots[r][1] in active) for r in idle)),
            )
            if sig not in seen:
                seen.add(sig)
                out.append((solos, pairs))
        return out

    def _dests(self, site: int, mask: int, goals: list[int]) -> list[int]:
        """Destinations for the bundle at `site`: every goal, or its committed target."""
        if self.target is None:
            return goals
        tg = {self.target[i] for i in self.P.members(mask)}
        if len(tg) != 1:
            return []
        (g,) = tg
        return [g] if g != site and self.P.is_goal(g) else []

    def pair_tasks(self, s: State, bundles: dict[int, int], goals: list[int]):
        """(skimmed sites, destination) tasks a pair could take from `s` (plan.py prunes goals with them)."""
        P = self.P
        sites = list(bundles)
        L = min(P.tail)
        groups: dict[frozenset, tuple[int, ...]] = {}
        ons_best: dict[tuple[int, int], tuple[int, ...]] = {}
        for base in sites:
            dests = self._dests(base, bundles[base], goals)
            if not dests:
                continue
            near = sorted((x for x in sites if x != base and P.D[base, x] <= L
                           and (self.target is None or self._dests(x, bundles[x], goals) == dests)),
                          key=lambda x: (P.D[base, x], x))
            prefix = (base,)
            chain = [prefix]
            mask = bundles[base]
            for x in near:
                mask |= bundles[x]
                if P.capacity_kind == "count" and mask.bit_count() > P.c2:
                    break
                prefix = prefix + (x,)
                chain.append(prefix)
            for grp in chain:
                fs = frozenset(grp)
                if fs in groups:
                    continue
                others = [x for x in sites if x not in fs]
                if not P.working_clear(grp, others):
                    continue
                groups[fs] = grp
            if self.ons:
                for g in dests:
                    for grp in reversed(chain):  # largest feasible prefix first
                        fs = frozenset(grp)
                        if g in fs or fs not in groups:
                            continue
                        if not self._merge_alive(s, bundles, grp, g):
                            continue
                        ons_best[(base, g)] = groups[fs]
                        break
        if self.ons:
            uniq = {(frozenset(grp), g): grp for (base, g), grp in ons_best.items()}
            return [(grp, g) for (fs, g), grp in uniq.items()]
        return [(grp, g) for grp in groups.values() for g in self._dests(grp[0], bundles[grp[0]], goals)
                if g not in grp]

    def _merge_alive(self, s: State, bundles: dict[int, int], grp: tuple[int, ...], g: int) -> bool:
        locs = list(s.locs)
        for x in grp:
            for i in self.P.members(bundles[x]):
                locs[i] = g
        return self.alive(State(tuple(locs), s.robots))

    @staticmethod
    def _combos(solo_tasks, pair_tasks, a: int, b: int, deadline: float | None = None,
                heartbeat: Callable[[], None] | None = None):
        tick = itertools.count()

        def check() -> None:
            if next(tick) % 2048:
                return
            if heartbeat is not None:
                heartbeat()
            if deadline is not None and time.perf_counter() > deadline:
                raise SearchLimit("time limit reached while enumerating joint steps")

        for st in itertools.combinations(solo_tasks, a):
            check()
            used = [x for src, _ in st for x in src]
            if len(set(used)) != len(used):
                continue
            used_set = set(used)
            for pt in itertools.combinations(pair_tasks, b):
                check()
                allsrc = [x for src, _ in pt for x in src]
                if used_set.intersection(allsrc) or len(set(allsrc)) != len(allsrc):
                    continue
                yield st, pt

    def solo_cost(self, s: State, r: int, task, bundles) -> float:
        P = self.P
        (src,), g = task
        site, partner = s.robots[r]
        if P.blocked[site, src] or not P.can_single(r, bundles[src]):
            return INF
        return P.D[site, src] + P.D[src, g] + (P.split_cost if partner >= 0 else 0.0)

    def pair_cost(self, s: State, pair: tuple[int, int], task, bundles) -> tuple[float, int]:
        P = self.P
        grp, g = task
        a, b = pair
        (sa, pa), (sb, pb) = s.robots[a], s.robots[b]
        mask = 0
        for x in grp:
            mask |= bundles[x]
        perim = self._perimeter(grp)
        if not P.can_pair(a, b, mask, perim):
            return INF, -1
        joined = pa == b
        extra = 0.0 if joined else P.dock_cost + P.split_cost * ((pa >= 0) + (pb >= 0))
        best, best_base = INF, -1
        for base in self.bases(grp):
            if P.blocked[base, g]:
                continue
            if joined:
                if P.blocked[sa, base]:
                    continue
                transit = P.D[sa, base]
            else:
                if P.blocked[sa, base] or P.blocked[sb, base]:
                    continue
                la, lb = P.D[sa, base], P.D[sb, base]
                transit = max(la, lb) if P.combine == "max" else la + lb
            c = transit + P.D[base, g]
            if c < best:
                best, best_base = c, base
        return best + perim + extra, best_base

    def _perimeter(self, grp: tuple[int, ...]) -> float:
        """Skimming tour length of a site group (cached: it depends on the sites only)."""
        hit = self._grp_cache.get(grp)
        if hit is None:
            hit = self._grp_cache[grp] = (
                geo.hull_perimeter([tuple(self.P.pos[x]) for x in grp]) if len(grp) > 1 else 0.0)
        return hit

    def bases(self, grp: tuple[int, ...]) -> tuple[int, ...]:
        """Sites a pair may start skimming from: hull vertices (so the tour is exactly the perimeter)
        with every skimmed site within one tail length (the nearby set B̂ of §4.4.1)."""
        hit = self._base_cache.get(grp)
        if hit is None:
            pts = [tuple(self.P.pos[x]) for x in grp]
            verts = set(geo.hull_polygon(pts)) if len(grp) >= 3 else {(float(p[0]), float(p[1])) for p in pts}
            L = min(self.P.tail)
            hit = tuple(x for x, p in zip(grp, pts, strict=True) if (float(p[0]), float(p[1])) in verts
                        and all(self.P.D[x, y] <= L for y in grp))
            self._base_cache[grp] = hit
        return hit

    def _joint(self, s: State, bundles, solos, pairs, combos):
        P = self.P
        for n_combo, (st, pt) in enumerate(combos):
            if n_combo % 256 == 0:
                if self.heartbeat is not None:
                    self.heartbeat()
                if self.deadline is not None and time.perf_counter() > self.deadline:
                    raise SearchLimit("time limit reached while expanding a node")
            cs = [[self.solo_cost(s, r, t, bundles) for t in st] for r in solos]
            v1, a1 = assign_small(cs, P.combine) if len(solos) <= 4 else assign(np.array(cs, dtype=float), P.combine)
            if v1 == INF:
                continue
            pc = [[self.pair_cost(s, pr, t, bundles) for t in pt] for pr in pairs]
            cp = [[c for c, _ in row] for row in pc]
            v2, a2 = assign_small(cp, P.combine) if len(pairs) <= 4 else assign(np.array(cp, dtype=float), P.combine)
            if v2 == INF:
                continue
            solo = [(solos[ui], st[ti], float(cs[ui][ti])) for ui, ti in a1]
            pair = [(pairs[ui], pt[ti], float(cp[ui][ti]), pc[ui][ti][1]) for ui, ti in a2]
            self.generated += 1
            yield self.apply(s, bundles, solo, pair)

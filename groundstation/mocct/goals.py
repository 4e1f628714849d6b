"""Oracle over object -> site variables: is the goal formula still reachable from a bundle layout?

A search node fixes which objects are bundled together (they must end at the same site) and
which bundles can still move.  Future merges are not modelled, so the check is a relaxation:
it never prunes a node from which a satisfying plan exists (sound pruning).

Count-symmetric formulas (no object constants) are answered from a goal-count table built once
per problem (`counts.py`); the others by z3 (one solver, the formula asserted once, push/pop per
query, answers memoised).  `use_table=False` forces z3 (tests compare the two).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import z3

from groundstation.mocct.counts import CountTable
from groundstation.mocct.formula import START, Formula

# A group: (member object ids, where) with where = "start" (at own start site, may move to any goal),
# "goal" (at a goal, may move to any goal), or ("fixed", loc) (cannot move again; loc is START or goal index).
Group = tuple[tuple[str, ...], object]
Layout = frozenset[Group]


def lowest_level(levels: list[float], ok: Callable[[float], bool]) -> float:
    """The smallest of the sorted `levels` for which the monotone `ok` holds (inf when none does):
    a bisection, so O(log n) solver or table queries."""
    if not ok(levels[-1]):
        return math.inf
    lo, hi = 0, len(levels) - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if ok(levels[mid]):
            hi = mid
        else:
            lo = mid + 1
    return levels[lo]


@dataclass
class GoalOracle:
    """Caches z3 answers per bundle layout; the formula is asserted once."""

    formula: Formula
    use_table: bool = True
    vars: dict[str, z3.ArithRef] = field(init=False)
    table: CountTable | None = field(init=False, default=None)
    _solver: z3.Solver | None = field(init=False, default=None)
    _sat: dict[Layout, bool] = field(default_factory=dict, init=False)
    _must: dict[tuple[Layout, tuple], frozenset[str]] = field(default_factory=dict, init=False)
    _minmax: dict[tuple, float] = field(default_factory=dict, init=False)
    checks: int = field(default=0, init=False)  # z3 checks made
    table_checks: int = field(default=0, init=False)  # queries answered by the count table
    _eqs: dict = field(default_factory=dict, init=False)

    def __post_init__(self) -> None:
        self.vars = {o: z3.Int(f"loc_{o}") for o in self.formula.objects}
        if self.use_table:
            self.table = CountTable.build(self.formula)

    @property
    def solver(self) -> z3.Solver:
        """The z3 solver with the formula asserted once (built on first use: table formulas rarely need it)."""
        if self._solver is None:
            self._solver = z3.Solver()
            k = len(self.formula.goals)
            for v in self.vars.values():
                self._solver.add(v >= START, v < k)
            self._solver.add(self.formula.to_z3(self.vars))
        return self._solver

    def _table_sat(self, layout: Layout, stay: dict[str, int] | None = None) -> bool:
        """Count-table satisfiability; groups with a member in `stay` are pinned to its location."""
        assert self.table is not None
        self.table_checks += 1
        if not stay:
            return self.table.satisfiable(list(layout))
        groups = []
        for members, where in layout:
            pin = next((stay[o] for o in members if o in stay), None)
            groups.append((members, where if pin is None else ("fixed", pin)))
        return self.table.satisfiable(groups)

    def _constrain(self, layout: Layout) -> None:
        for members, where in layout:
            first = self.vars[members[0]]
            for o in members[1:]:
                self.solver.add(self.vars[o] == first)
            if where == "goal":
                self.solver.add(first != START)
            elif isinstance(where, tuple):
                self.solver.add(first == where[1])

    def satisfiable(self, layout: Layout) -> bool:
        """Can some arrangement consistent with `layout` satisfy the formula?"""
        hit = self._sat.get(layout)
        if hit is None and self.table is not None:
            hit = self._sat[layout] = self._table_sat(layout)
        if hit is None:
            self.solver.push()
            self._constrain(layout)
            self.checks += 1
            hit = self.solver.check() == z3.sat
            self.solver.pop()
            self._sat[layout] = hit
        return hit

    def must_move(self, layout: Layout, current: dict[str, int]) -> frozenset[str]:
        """Objects that leave their current location in every satisfying arrangement (empty if unsat)."""
        key = (layout, tuple(sorted(current.items())))
        hit = self._must.get(key)
        if hit is not None:
            return hit
        if self.table is not None:
            must = set()
            if self._table_sat(layout):
                must = {o for o in current if not self._table_sat(layout, {o: current[o]})}
            hit = self._must[key] = frozenset(must)
            return hit
        self.solver.push()
        self._constrain(layout)
        self.checks += 1
        must: set[str] = set()
        if self.solver.check() == z3.sat:
            undecided = set(current)
            self._clear(undecided, current)
            for o in sorted(undecided):
                if o not in undecided:
                    continue
                self.checks += 1
                if self.solver.check(self._eq(o, current[o])) == z3.sat:
                    undecided.discard(o)
                    self._clear(undecided, current)
                else:
                    must.add(o)
                    undecided.discard(o)
        self.solver.pop()
        hit = frozenset(must)
        self._must[key] = hit
        return hit

    def _clear(self, undecided: set[str], current: dict[str, int]) -> None:
        """Drop objects the last model already keeps in place (a witness that they need not move)."""
        model = self.solver.model()
        for o in list(undecided):
            if model.eval(self.vars[o], model_completion=True).as_long() == current[o]:
                undecided.discard(o)

    def min_max_move(self, layout: Layout, current: dict[str, int], weight: dict[str, float]) -> float:
        """min over satisfying arrangements of max weight[o] over the objects that leave their place.

        With weight = (robot reach + shortest tow) this is an admissible A* heuristic: every object
        that moves costs at least its weight in some step, and a step costs at least any unit's J."""
        levels = sorted({0.0, *weight.values()})
        if self.table is not None:
            key = (layout, tuple(sorted(current.items())), tuple(sorted(weight.items())))
            hit = self._minmax.get(key)
            if hit is None:
                hit = self._minmax[key] = self._table_min_max(layout, current, weight, levels)
            return hit
        self.solver.push()
        self._constrain(layout)
        try:
            def ok(t: float) -> bool:
                self.checks += 1
                stay = [self._eq(o, current[o]) for o in current if weight[o] > t]
                return self.solver.check(*stay) == z3.sat

            return lowest_level(levels, ok)
        finally:
            self.solver.pop()

    def _table_min_max(self, layout: Layout, current: dict[str, int], weight: dict[str, float],
                       levels: list[float]) -> float:
        def ok(t: float) -> bool:
            return self._table_sat(layout, {o: current[o] for o in current if weight[o] > t})

        return lowest_level(levels, ok)

    def _eq(self, o: str, value: int) -> z3.BoolRef:
        key = (o, value)
        hit = self._eqs.get(key)
        if hit is None:
            hit = self._eqs[key] = self.vars[o] == value
        return hit

    def cheapest_arrangement(self, cost: dict[str, list[float]], layout: Layout = frozenset()) -> dict[str, int]:
        """A satisfying arrangement minimising Σ cost[o][loc_o] (index 0 = stay, k+1 = goal k): from the
        count table (one assignment problem per satisfying count vector), else z3 Optimize."""
        if self.table is not None:
            fixed = {o: where[1] for members, where in layout if isinstance(where, tuple) for o in members}
            self.table_checks += 1
            arr = self.table.cheapest(cost, fixed)
            if arr is None:
                raise ValueError("formula unsatisfiable")
            return arr
        opt = z3.Optimize()
        k = len(self.formula.goals)
        for v in self.vars.values():
            opt.add(v >= START, v < k)
        opt.add(self.formula.to_z3(self.vars))
        for members, where in layout:
            if isinstance(where, tuple):
                opt.add(*[self.vars[o] == where[1] for o in members])
        terms = []
        for o, v in self.vars.items():
            mm = [int(round(c * 1000)) for c in cost[o]]
            terms.append(z3.Sum([z3.If(v == loc, mm[loc + 1], 0) for loc in range(START, k)]))
        opt.minimize(z3.Sum(terms))
        self.checks += 1
        if opt.check() != z3.sat:
            raise ValueError("formula unsatisfiable")
        model = opt.model()
        return {o: model.eval(v, model_completion=True).as_long() for o, v in self.vars.items()}

    def initially_satisfiable(self) -> bool:
        return self.satisfiable(frozenset(((o,), "start") for o in self.formula.objects))

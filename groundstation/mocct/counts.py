"""Goal-count table: answer "can the formula still hold?" without a z3 call per search node.

Why: a formula that names no object constant (F1, F2, F3 and most lab formulas) cannot tell two
objects with the same formula-visible labels apart, so its truth depends only on how many objects
of each label class sit at each location (own start, g1 … gk).  We evaluate the formula once per
count vector (`Formula.holds` on a representative arrangement) and keep the satisfying vectors.
A bundle layout is then satisfiable iff some satisfying vector is a sum of per-bundle placements —
a small dynamic programme over bundle types.  `CountTable.build` returns None when the formula is
not count-symmetric or the table would be too large; the oracle then stays with z3.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from groundstation.mocct.formula import START, At, BinOp, Count, Formula, Label, Node, Not, Quant, Var

MAX_VECTORS = 60_000  # formula evaluations allowed when building a table (≈ 1 s)


def _symmetric(node: Node, bound: frozenset[str]) -> bool:
    """True when no object constant appears (only bound variables refer to objects)."""
    if isinstance(node, Var):
        return node.name in bound
    if isinstance(node, (Label, At)):
        return node.obj.name in bound
    if isinstance(node, (Count, Quant)):
        return _symmetric(node.body, bound | {node.var})
    if isinstance(node, Not):
        return _symmetric(node.arg, bound)
    if isinstance(node, BinOp):
        return _symmetric(node.left, bound) and _symmetric(node.right, bound)
    return True


def _labels_used(node: Node) -> set[str]:
    if isinstance(node, Label):
        return {node.label}
    if isinstance(node, (Count, Quant)):
        return _labels_used(node.body)
    if isinstance(node, Not):
        return _labels_used(node.arg)
    if isinstance(node, BinOp):
        return _labels_used(node.left) | _labels_used(node.right)
    return set()


def _compositions(total: int, parts: int):
    """All tuples of `parts` non-negative ints summing to `total`."""
    for cuts in itertools.combinations(range(total + parts - 1), parts - 1):
        prev, out = -1, []
        for c in cuts:
            out.append(c - prev - 1)
            prev = c
        out.append(total + parts - 2 - prev)
        yield tuple(out)


@dataclass
class CountTable:
    """Satisfying count vectors, flattened as counts[class * L + location] (location 0 = own start)."""

    formula: Formula
    classes: tuple[tuple[str, ...], ...]  # objects per label class
    cls_of: dict[str, int]
    n_loc: int  # 1 + number of goals
    satisfying: frozenset[tuple[int, ...]]
    _sat_list: list[tuple[int, ...]] = field(default_factory=list)

    @classmethod
    def build(cls, formula: Formula, max_vectors: int = MAX_VECTORS) -> CountTable | None:
        if not _symmetric(formula.root, frozenset()):
            return None
        used = _labels_used(formula.root)
        groups: dict[frozenset[str], list[str]] = {}
        for o in formula.objects:
            groups.setdefault(formula.labels[o] & used, []).append(o)
        classes = tuple(tuple(g) for g in groups.values())
        n_loc = 1 + len(formula.goals)
        size = 1
        for c in classes:
            size *= math.comb(len(c) + n_loc - 1, n_loc - 1)
        if size > max_vectors:
            return None
        sat = []
        per_class = [list(_compositions(len(c), n_loc)) for c in classes]
        for combo in itertools.product(*per_class):
            loc: dict[str, int] = {}
            for objs, counts in zip(classes, combo, strict=True):
                i = 0
                for where, k in enumerate(counts):
                    for o in objs[i:i + k]:
                        loc[o] = where - 1  # location 0 is START (-1)
                    i += k
            if formula.holds(loc):
                sat.append(tuple(x for counts in combo for x in counts))
        cls_of = {o: ci for ci, objs in enumerate(classes) for o in objs}
        return cls(formula, classes, cls_of, n_loc, frozenset(sat), sat)

    # -- feasibility ---------------------------------------------------------------------------
    def _vector(self, members: tuple[str, ...]) -> tuple[int, ...]:
        v = [0] * len(self.classes)
        for o in members:
            v[self.cls_of[o]] += 1
        return tuple(v)

    def _allowed(self, where: object) -> tuple[int, ...]:
        k = self.n_loc - 1
        if where == "start":
            return tuple(range(k + 1))
        if where == "goal":
            return tuple(range(1, k + 1))
        assert isinstance(where, tuple)
        return (where[1] + 1,)  # ("fixed", loc) with loc = START or a goal index

    def satisfiable(self, groups: list[tuple[tuple[str, ...], object]]) -> bool:
        """Is some satisfying count vector a sum of placements of these groups?  (members, where)
        with where as in goals.Layout; objects not in any group are ignored (none in practice)."""
        if not self.satisfying:
            return False
        types: dict[tuple[tuple[int, ...], tuple[int, ...]], int] = {}
        for members, where in groups:
            key = (self._vector(members), self._allowed(where))
            types[key] = types.get(key, 0) + 1
        if not types:
            return (0,) * (len(self.classes) * self.n_loc) in self.satisfying
        order = sorted(types.items(), key=lambda kv: math.comb(kv[1] + len(kv[0][1]) - 1, len(kv[0][1]) - 1))
        C, L = len(self.classes), self.n_loc
        dims = C * L
        states: set[tuple[int, ...]] = {(0,) * dims}
        for (vec, allowed), mult in order[:-1]:
            nxt: set[tuple[int, ...]] = set()
            for comp in _compositions(mult, len(allowed)):
                add = [0] * dims
                for loc, k in zip(allowed, comp, strict=True):
                    for c in range(C):
                        add[c * L + loc] += k * vec[c]
                for v in states:
                    nxt.add(tuple(a + b for a, b in zip(v, add, strict=True)))
            states = nxt
        (vec, allowed), mult = order[-1]
        return any(self._fits(s, v, vec, allowed, mult) for v in states for s in self._sat_list)

    def _fits(self, s, v, vec, allowed, mult) -> bool:
        """Is s - v exactly `mult` groups of class vector `vec` spread over `allowed`?"""
        C, L = len(self.classes), self.n_loc
        total = 0
        for loc in range(L):
            ks = set()
            for c in range(C):
                d = s[c * L + loc] - v[c * L + loc]
                if d < 0:
                    return False
                if vec[c] == 0:
                    if d:
                        return False
                    continue
                if d % vec[c]:
                    return False
                ks.add(d // vec[c])
            if len(ks) > 1:
                return False
            k = ks.pop() if ks else 0
            if k and loc not in allowed:
                return False
            total += k
        return total == mult

    # -- the committed arrangement ----------------------------------------------------------------
    def cheapest(self, cost: dict[str, list[float]], fixed: dict[str, int]) -> dict[str, int] | None:
        """Satisfying arrangement minimising Σ cost[o][loc + 1]: per satisfying count vector, a
        per-class assignment of objects to location slots (linear_sum_assignment); `fixed` pins objects."""
        L = self.n_loc
        big = 1e9
        mats = []
        for objs in self.classes:
            m = np.array([cost[o] for o in objs], dtype=float).reshape(len(objs), L)
            for i, o in enumerate(objs):
                if o in fixed:
                    keep = m[i, fixed[o] + 1]
                    m[i, :] = big
                    m[i, fixed[o] + 1] = keep
            mats.append(m)
        best, best_arr = math.inf, None
        for s in sorted(self._sat_list):
            total, arr = 0.0, {}
            for c, objs in enumerate(self.classes):
                if not objs:
                    continue
                slots = [loc for loc in range(L) for _ in range(s[c * L + loc])]
                sub = mats[c][:, slots]
                r, k = linear_sum_assignment(sub)
                val = float(sub[r, k].sum())
                if val >= big:
                    total = math.inf
                    break
                total += val
                for i, j in zip(r.tolist(), k.tolist(), strict=True):
                    arr[objs[i]] = slots[j] - 1
            if total < best - 1e-9:
                best, best_arr = total, arr
        return best_arr


__all__ = ["START", "CountTable"]

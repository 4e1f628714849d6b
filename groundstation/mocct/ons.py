"""ONS's polynomial step builder (Kim 2017, §4.4.2): joint steps without enumerating every unit set.

Why: a full enumeration of a node's joint steps is exponential in the robots and tasks; above
`Space.joint_cap` evaluations ONS builds its steps here instead, so large problems stay
polynomial per node. The steps are valid in the full model (space.py applies them).
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from groundstation.mocct.model import Problem

INF = math.inf
GREEDY_LEVELS = 32  # step-cost thresholds tried per node (x 2 orderings)


class StepSpace(Protocol):
    """What the builder asks of the search space (space.Space, which calls it): a Protocol, so this
    module does not import space.py back (no import circle). States are space.State."""

    P: Problem
    generated: int

    def solo_cost(self, s: Any, r: int, task: Any, bundles: Any) -> float: ...

    def pair_cost(self, s: Any, pair: tuple[int, int], task: Any, bundles: Any) -> tuple[float, int]: ...

    def apply(self, s: Any, bundles: Any, solos: Any, pairs: Any) -> Any: ...


def greedy_steps(space: StepSpace, s: Any, bundles, solo_tasks, pair_tasks):
    """ONS's polynomial step builder: every (unit, task) option is costed once — O(m·T_solo +
    m²·T_pair) — then, for GREEDY_LEVELS step-cost thresholds τ and two orderings (most objects
    first; cheapest first), disjoint options of cost <= τ are taken greedily.  Each threshold gives
    one joint step, from a single short transfer up to every robot busy; each task also appears
    alone with its cheapest unit, so every sequential plan stays reachable."""
    P = space.P
    opts = []  # (cost, n_objects, robots, sites, solo?, task, base)
    if P.mode != "pair":
        for r in range(P.m):
            for t in solo_tasks:
                c = space.solo_cost(s, r, t, bundles)
                if c < INF:
                    opts.append((c, bundles[t[0][0]].bit_count(), (r,), frozenset(t[0]), True, t, t[0][0]))
    if P.mode != "single":
        for a in range(P.m):
            for b in range(a + 1, P.m):
                for t in pair_tasks:
                    c, base = space.pair_cost(s, (a, b), t, bundles)
                    if c < INF:
                        n = sum(bundles[x].bit_count() for x in t[0])
                        opts.append((c, n, (a, b), frozenset(t[0]), False, t, base))
    if not opts:
        return
    levels = sorted({o[0] for o in opts})
    if len(levels) > GREEDY_LEVELS:
        idx = np.linspace(0, len(levels) - 1, GREEDY_LEVELS).round().astype(int)
        levels = [levels[i] for i in sorted(set(idx.tolist()))]
    by_objects = sorted(opts, key=lambda o: (-o[1], o[0], o[2]))
    by_rate = sorted(opts, key=lambda o: (o[0] / o[1], o[0], o[2]))
    seen = set()
    single: dict[tuple, tuple] = {}  # each task once, by its cheapest unit: sequential plans stay reachable
    for o in opts:
        if o[5] not in single or o[0] < single[o[5]][0]:
            single[o[5]] = o
    candidates = [[o] for o in single.values()]
    for tau in levels:
        for order in (by_objects, by_rate):
            used_r: set[int] = set()
            used_s: set[int] = set()
            solo, pair = [], []
            for o in order:
                if o[0] > tau + 1e-12 or used_r.intersection(o[2]) or used_s & o[3]:
                    continue
                used_r.update(o[2])
                used_s |= o[3]
                (solo if o[4] else pair).append(o)
            candidates.append(solo + pair)
    for chosen in candidates:
        sig = tuple(sorted((o[2], o[5]) for o in chosen))
        if not sig or sig in seen:
            continue
        seen.add(sig)
        space.generated += 1
        yield space.apply(s, bundles, [(o[2][0], o[5], o[0]) for o in chosen if o[4]],
                          [(o[2], o[5], o[0], o[6]) for o in chosen if not o[4]])

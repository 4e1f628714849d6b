"""Best-first search over the MOCCT state space (Kim 2017, §4.4): Exact, Basic, ONS and anytime B&B.

Exact is uniform-cost search (no h), Basic is A* with the admissible heuristics of space.py, ONS
is weighted A* on the restricted space (`Space(ons=True)`) with a greedy dive, and `anytime` is
branch and bound over the full space seeded with ONS's plan (plan.py picks them). See space.py
for the states, the joint steps and the heuristics; ons.py for ONS's greedy step builder.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass

from groundstation.mocct.space import INF, SearchLimit, Space, State, UnitMove

__all__ = ["Progress", "SearchLimit", "SearchResult", "anytime", "best_first"]


@dataclass
class SearchResult:
    cost: float
    moves: list[tuple[UnitMove, ...]]
    states: list[State]
    expanded: int
    generated: int
    lower_bound: float
    optimal: bool


Progress = Callable[[int, float | None], None]  # (expanded states, certified bound or None)


def best_first(
    space: Space,
    weight: float = 1.0,
    use_h: bool = True,
    refine: bool = True,
    time_limit: float | None = None,
    max_expansions: int | None = None,
    upper_bound: float = INF,
    dive_after: int | None = None,
    progress: Progress | None = None,
) -> SearchResult | None:
    """A* (weight 1), weighted A*, or uniform-cost (use_h False); prunes dead nodes (count table / z3).

    Nodes with f >= `upper_bound` are dropped (branch and bound).  `dive_after` (ONS): after that many
    expansions — or half the time limit — the open list is re-ordered by progress (objects still off
    their committed target, then f), a greedy dive that ends in at most n further steps when nothing
    is blocked.  Returns None when the space is exhausted without a plan below the bound; raises
    SearchLimit on budget exhaustion.
    """
    t0 = time.perf_counter()
    space.deadline = None if time_limit is None else t0 + time_limit
    try:
        return _best_first(space, weight, use_h, refine, time_limit, max_expansions, upper_bound, t0,
                           dive_after, progress)
    finally:
        space.deadline = None
        space.heartbeat = None


def _best_first(space: Space, weight: float, use_h: bool, refine: bool, time_limit: float | None,
                max_expansions: int | None, upper_bound: float, t0: float, dive_after: int | None,
                progress: Progress | None) -> SearchResult | None:
    root = space.root()
    h0 = space.h_cheap(root) if use_h else 0.0
    counter = itertools.count()
    # entries: (dive key, f, h, g, tie, state, refined); the dive key is 0 until the dive starts
    open_: list = [(0, weight * h0, h0, 0.0, next(counter), root, False)]
    parent: dict = {space.key(root): (None, None, root)}
    best_g: dict = {space.key(root): 0.0}
    closed: dict = {}  # key -> g at expansion; a cheaper path re-opens the node (h may be inconsistent)
    expanded = 0
    eps = 1e-9
    diving = False
    dive_time = None if (dive_after is None or time_limit is None) else t0 + 0.5 * time_limit
    now = [0.0]  # the f being expanded, for the heartbeat

    if progress is not None:
        space.heartbeat = lambda: progress(expanded, bound(now[0]) if not diving else None)

    def bound(f: float) -> float:
        return f if weight == 1 else 0.0

    def limit(f: float) -> SearchLimit:
        return SearchLimit(f"time limit {time_limit:g} s exhausted after {expanded} expansions", expanded, bound(f))

    while open_:
        if dive_after is not None and not diving and (
                expanded >= dive_after or (dive_time is not None and time.perf_counter() > dive_time)):
            diving = True
            open_ = [(space.dive_key(e[5]),) + e[1:] for e in open_]
            heapq.heapify(open_)
        _, f, h, g, _, s, refined = heapq.heappop(open_)
        k = space.key(s)
        if g > best_g.get(k, INF) + eps or closed.get(k, INF) <= g + eps:
            continue
        if g + h >= upper_bound - eps:
            continue
        if use_h and refine and not refined:
            if time_limit is not None and time.perf_counter() - t0 > time_limit:
                raise limit(f)
            h2 = space.h_refined(s)
            if h2 > h + eps:
                dk = space.dive_key(s) if diving else 0
                heapq.heappush(open_, (dk, g + weight * h2, h2, g, next(counter), s, True))
                continue
        if space.satisfied(s):
            return _result(space, parent, k, g, expanded, lb=bound(g), optimal=weight == 1.0)
        if not space.alive(s):
            closed[k] = g
            continue
        closed[k] = g
        expanded += 1
        now[0] = f
        if progress is not None:
            progress(expanded, bound(f) if weight == 1 and not diving else None)
        if max_expansions is not None and expanded > max_expansions:
            raise SearchLimit(f"expansion budget {max_expansions} exhausted", expanded, bound(f))
        if time_limit is not None and time.perf_counter() - t0 > time_limit:
            raise limit(f)
        try:
            children = list(space.successors(s))
        except SearchLimit:
            raise limit(f) from None
        for c, child, moves in children:
            g2 = g + c
            k2 = space.key(child)
            if g2 >= best_g.get(k2, INF) - eps:
                continue
            h2 = space.h_cheap(child) if use_h else 0.0
            if g2 + h2 >= upper_bound - eps:
                continue
            best_g[k2] = g2
            parent[k2] = (k, moves, child)
            dk = space.dive_key(child) if diving else 0
            heapq.heappush(open_, (dk, g2 + weight * h2, h2, g2, next(counter), child, False))
    return None


def _result(space: Space, parent: dict, k, g: float, expanded: int, lb: float, optimal: bool) -> SearchResult:
    moves, states = [], []
    while k is not None:
        pk, mv, st = parent[k]
        states.append(st)
        if mv is not None:
            moves.append(mv)
        k = pk
    moves.reverse()
    states.reverse()
    return SearchResult(g, moves, states, expanded, space.generated, lb, optimal)


def anytime(space_full: Space, incumbent: SearchResult, time_limit: float | None,
            progress: Progress | None = None) -> SearchResult:
    """Branch and bound over the full model, seeded with ONS's plan as the upper bound.

    The result carries a certified lower bound: the incumbent's cost when the search finishes
    (then it is optimal), else the smallest f = g + h_must left in the open list."""
    root_bound = incumbent.lower_bound or 0.0
    try:
        res = best_first(space_full, time_limit=time_limit, upper_bound=incumbent.cost + 1e-9, progress=progress)
    except SearchLimit as exc:
        incumbent.lower_bound = min(max(exc.bound, root_bound), incumbent.cost)
        incumbent.optimal = False
        incumbent.expanded += exc.expanded
        return incumbent
    if res is not None and res.cost < incumbent.cost - 1e-9:
        res.expanded += incumbent.expanded
        res.lower_bound, res.optimal = res.cost, True
        return res
    incumbent.lower_bound, incumbent.optimal = incumbent.cost, True
    return incumbent

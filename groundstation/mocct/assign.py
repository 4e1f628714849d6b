"""Unit-to-task assignment for one MOCCT joint step (Kim 2017, eq 4.2): the cheapest way to give each
active unit one task under COMBINE max (bottleneck) or sum (Hungarian).

Why its own module: the state space (space.py) asks it once per candidate step; it is plain
combinatorics with no knowledge of states.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.optimize import linear_sum_assignment

INF = math.inf

_PERMS = {k: list(itertools.permutations(range(k))) for k in range(2, 5)}


def assign_small(cost: list[list[float]], combine: str) -> tuple[float, list[tuple[int, int]]]:
    """The same assignment for k <= 4 units by enumerating permutations (lexicographic (max, sum) for
    max: what the thresholded Hungarian returns) — why: numpy/scipy overhead dominates tiny matrices."""
    k = len(cost)
    if k == 0:
        return 0.0, []
    if k == 1:
        return cost[0][0], [(0, 0)]
    best, best_p = (INF, INF), None
    for perm in _PERMS[k]:
        vals = [cost[i][perm[i]] for i in range(k)]
        total = sum(vals)
        key = (max(vals), total) if combine == "max" else (total, 0.0)
        if key < best:
            best, best_p = key, perm
    if best_p is None or best[0] == INF:
        return INF, []
    return best[0], [(i, best_p[i]) for i in range(k)]


def assign(cost: np.ndarray, combine: str) -> tuple[float, list[tuple[int, int]]]:
    """Square assignment (units x tasks): Hungarian for sum; bottleneck (min-max) for max."""
    k = cost.shape[0]
    if k == 0:
        return 0.0, []
    if k == 1:
        return float(cost[0, 0]), [(0, 0)]
    big = 1e9
    finite = np.where(np.isfinite(cost), cost, big)
    if combine == "sum":
        r, c = linear_sum_assignment(finite)
        total = float(finite[r, c].sum())
        return (total if total < big else INF), list(zip(r.tolist(), c.tolist(), strict=True))
    values = np.unique(finite[finite < big])
    lo, hi, best = 0, len(values) - 1, None
    while lo <= hi:  # smallest threshold with a perfect assignment below it
        mid = (lo + hi) // 2
        masked = np.where(finite <= values[mid], finite, big)
        r, c = linear_sum_assignment(masked)
        if (masked[r, c] < big).all():
            best, hi = (r, c), mid - 1
        else:
            lo = mid + 1
    if best is None:
        return INF, []
    r, c = best
    return float(finite[r, c].max()), list(zip(r.tolist(), c.tolist(), strict=True))

"""Path simplification after the search (after OMPL's PathSimplifier: shortcut pairs of states).

The searched path is the tree's best, and a tree node keeps the parent it was added with, so a
larger tree rarely offers a shorter way into the goal region and the path meanders. Here pairs of
path nodes (i, j), and node i with the goal centre, are reconnected by one primitive (U0, whose
travel d is free) or by two primitives whose mean displacements meet at one of the two
intersections of their reach circles, so the shortcut lands exactly (nominally) on node j. The
rest of the path keeps its planned states, and the adjustable planner re-aims each step at them,
so the same steps follow, but every particle set is *re-propagated* from the new beliefs through
NEW_STATE and PROPAGATE (risk, reliability, robot navigation from the new rest poses). A
candidate replaces the path when its alpha-weighted cost is lower; all candidates of a round are
propagated together, one batch per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundstation.planning.geometry import Workspace
from groundstation.planning.models import Model
from groundstation.planning.rrt import Tree, TreeConfig, extend
from groundstation.planning.search import (
    GoalRegion,
    SearchResult,
    Weights,
    chain_costs,
    in_goal,
    result,
    totals,
)

NEAR_MISS = 0.25       # a fixed-travel primitive may shortcut to a node this fraction off its travel


@dataclass(frozen=True)
class SimplifyConfig:
    rounds: int = 3             # accept the best improvement this many times at most
    min_gain: float = 1e-9      # relative cost decrease that counts as an improvement
    span: int = 8               # shortcut at most this many transitions at once
    budget: int = 300           # candidates per round (a random subset beyond it, as OMPL draws random pairs)


@dataclass
class _Cand:
    steps: list[tuple[int, float, np.ndarray]]   # (action, param, target xy) still to take
    node: int                                    # current node


def simplify(tree: Tree, res: SearchResult, ws: Workspace, model: Model, cfg: TreeConfig, goal: GoalRegion,
             weights: Weights, rng: np.random.Generator, sc: SimplifyConfig = SimplifyConfig()) -> SearchResult:
    """A cheaper path to the goal region than `res` built from shortcuts of it, or `res` itself."""
    best = res
    for _ in range(sc.rounds):
        nxt = _round(tree, best, ws, model, cfg, goal, weights, rng, sc)
        if nxt is None or nxt.total >= best.total - sc.min_gain * max(1.0, abs(best.total)):
            break
        best = nxt
    return best


def _reach(tree: Tree, a_i: int) -> tuple[float, float, float]:
    """(shortest, longest, per-param) planar travel of action a_i's mean displacement."""
    pr, s = tree.actions[a_i].primitive, tree.actions[a_i].sense
    if pr.kind == "analytic":
        unit = float(np.hypot(*pr.nominal(np.ones(1), s)[0, :2]))
        return unit * pr.d_range[0], unit * pr.d_range[1], unit
    L = float(np.hypot(*pr.nominal(np.zeros(1), s)[0, :2]))
    return L, L, 0.0


def _candidates(tree: Tree, path: tuple[int, ...], goal: GoalRegion, span: int) -> list[_Cand]:
    """Every shortcut of `path`: (i, j) with one U0 step (j >= i + 2) or two steps (j >= i + 3), and
    from each i straight to the goal centre; each followed by the path's own steps after j."""
    pos = [tree.state[k, :2] for k in path]
    suffix = [(int(tree.action[k]), float(tree.param[k]), tree.state[k, :2]) for k in path]
    centre = np.asarray(goal.position, float)
    reach = [_reach(tree, a) for a in range(len(tree.actions))]
    out: list[_Cand] = []
    N = len(path) - 1
    for i in range(N):
        for j in [*range(i + 2, min(i + span, N) + 1), N + 1]:     # N + 1: the goal centre, nothing after it
            tgt = centre if j == N + 1 else pos[j]
            rest = [] if j == N + 1 else suffix[j + 1:]
            if j == N + 1 and np.hypot(*(pos[N] - centre)) < 1e-3:
                continue
            gap = tgt - pos[i]
            d = float(np.hypot(*gap))
            if d < 1e-6:
                continue
            for a, (lo, hi, unit) in enumerate(reach):
                if unit > 0 and lo <= d <= hi:   # one free-travel step lands on the target
                    out.append(_Cand([(a, d / unit, tgt)] + rest, path[i]))
                elif unit == 0 and abs(d - hi) <= NEAR_MISS * hi:
                    # a fixed-travel step aimed at the target lands short or beyond it; the steps after
                    # it re-aim at their planned states (as the adjustable planner does) and make it up
                    out.append(_Cand([(a, 0.0, tgt)] + rest, path[i]))
            if j - i < 3 and j != N + 1:
                continue
            for a, (_, la, ua) in enumerate(reach):
                for b, (_, lb, ub) in enumerate(reach):
                    for q in _meet(pos[i], tgt, la, lb):
                        out.append(_Cand([(a, la / ua if ua else 0.0, q), (b, lb / ub if ub else 0.0, tgt)] + rest,
                                         path[i]))
    return out


def _meet(p: np.ndarray, q: np.ndarray, ra: float, rb: float) -> list[np.ndarray]:
    """The points at distance ra from p and rb from q (0, 1 or 2 of them)."""
    d = float(np.hypot(*(q - p)))
    if d < 1e-9 or d > ra + rb or d < abs(ra - rb):
        return []
    a = (ra * ra - rb * rb + d * d) / (2.0 * d)
    h = math.sqrt(max(ra * ra - a * a, 0.0))
    e = (q - p) / d
    m = p + a * e
    n = np.array([-e[1], e[0]])
    return [m + h * n] if h < 1e-9 else [m + h * n, m - h * n]


def _round(tree: Tree, res: SearchResult, ws: Workspace, model: Model, cfg: TreeConfig, goal: GoalRegion,
           weights: Weights, rng: np.random.Generator, sc: SimplifyConfig) -> SearchResult | None:
    """The cheapest of the shortcuts of `res.path` (up to `sc.budget` of them), each re-propagated, or None."""
    root = res.path[0]
    cands = _candidates(tree, res.path, goal, sc.span)
    if not cands:
        return None
    if len(cands) > sc.budget:
        cands = [cands[k] for k in np.sort(rng.choice(len(cands), sc.budget, replace=False))]
    live = list(range(len(cands)))
    while True:
        step = [c for c in live if cands[c].steps]
        if not step:
            break
        act = np.array([cands[c].steps[0][0] for c in step])
        par = np.array([cands[c].steps[0][1] for c in step])
        tgt = np.array([cands[c].steps[0][2] for c in step])
        nodes = extend(tree, ws, model, cfg, rng, np.array([cands[c].node for c in step]), act, par, tgt)
        for c, nd in zip(step, nodes, strict=True):
            cands[c].node = int(nd)
            cands[c].steps.pop(0)
        live = [c for c in live if cands[c].node >= 0]
    ends = np.array([cands[c].node for c in live], np.int64)
    if ends.size == 0:
        return None
    ends = ends[in_goal(tree.state[ends], goal)]
    if ends.size == 0:
        return None
    ct, ca, cr = chain_costs(tree, ends, root)
    total, jt, ja, js, pg = totals(tree, ends, goal, weights, ct, ca, cr)
    k = int(np.argmin(total))
    return result(tree, int(ends[k]), root, total[k], jt[k], ja[k], js[k], pg[k], res.candidates)

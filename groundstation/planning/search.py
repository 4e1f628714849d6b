"""SEARCH_PHASE (Algorithm 4): the alpha-weighted cost (eqs 3.2-3.4) to the best node in the goal region.

Each tree node has exactly one parent, so Dijkstra from the root settles every node the moment it is
reached: the cost-to-come is the parent's plus the node's own cost. We compute it level by level
over the whole tree with numpy (same result as popping a priority queue), then choose among the
nodes whose predicted state lies within the goal tolerance the one minimising

  J = alpha_time * J1 + alpha_accuracy * J2 + alpha_safety * J3,
  J1 = sum of node times (seconds x TIME_SCALE), J2 = sum of (1 - Pr(X_i near X^_i)) + (1 - C(X_N, X_G)),
  J3 = sum of per-transition collision probabilities (x SAFETY_SCALE), as eq 3.4 sums eq 3.2 over the path.

C is the goal closeness E[1 - (d/r)^2] of the final particles (0 outside the goal disc; scenario
`planner.goal_term = "closeness"`, the default) or Pr(X_N in the goal disc) (`"inside"`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundstation.planning.rrt import Tree

TWO_PI = 2.0 * math.pi
# Units of the cost (derivation: docs/goal-formulas.md "Units of J1, J2, J3"): J1 is counted in units
# of 1/60 s, J2 as probabilities, J3 in units of 1/14 of a predicted collision, so that the
# dissertation's own alpha values select its regimes in both Figure 3.9 (alpha_time 1e-5 / 1e-4 /
# 2e-4 / 3e-4: U0 / U1 / U1+U2 / U2) and Figure 3.15 (Path-1 / Path-2 / Path-3) with one cost.
# Costs are *reported* in seconds and probabilities.
TIME_SCALE = 60.0
SAFETY_SCALE = 14.0


@dataclass(frozen=True)
class Weights:
    time: float = 0.0002
    accuracy: float = 1.0
    safety: float = 0.0


@dataclass(frozen=True)
class GoalRegion:
    position: tuple[float, float]
    radius: float = 0.30
    heading: float | None = None
    heading_tolerance: float = math.pi / 4
    term: str = "closeness"         # J2's goal part: "closeness" (goal_closeness) | "inside" (goal_probability)


@dataclass(frozen=True)
class SearchResult:
    node: int
    path: tuple[int, ...]          # root .. node
    time_s: float
    accuracy: float
    safety: float
    total: float
    goal_probability: float
    candidates: int


def cost_to_come(tree: Tree) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cumulative (time s, accuracy, safety) from the root to every node."""
    n = tree.n
    ct, ca, cr = np.zeros(n), np.zeros(n), np.zeros(n)
    for level in tree.children_order()[1:]:
        par = tree.parent[level]
        ct[level] = ct[par] + tree.time[level]
        ca[level] = ca[par] + tree.acc[level]
        cr[level] = cr[par] + tree.risk[level]
    return ct, ca, cr


def in_goal(states: np.ndarray, goal: GoalRegion) -> np.ndarray:
    d = np.hypot(states[..., 0] - goal.position[0], states[..., 1] - goal.position[1])
    ok = d <= goal.radius
    if goal.heading is not None:
        dh = np.abs(np.mod(states[..., 2] - goal.heading + math.pi, TWO_PI) - math.pi)
        ok &= dh <= goal.heading_tolerance
    return ok


def goal_probability(tree: Tree, nodes: np.ndarray, goal: GoalRegion) -> np.ndarray:
    """Pr(X_N in the goal region) from each node's weighted particles."""
    p = tree.particles[nodes].astype(np.float64)
    w = tree.weights[nodes].astype(np.float64)
    return (w * in_goal(p, goal)).sum(axis=1)


def goal_closeness(tree: Tree, nodes: np.ndarray, goal: GoalRegion) -> np.ndarray:
    """E[1 - (d / radius)^2] over each node's weighted particles, 0 for particles outside the region.

    Why: §3.5.2 scores "how close the states are to the goal"; Pr(inside) alone rates a plan that
    ends on the rim like one that ends at the centre, so a better model could not pay off there."""
    p = tree.particles[nodes].astype(np.float64)
    w = tree.weights[nodes].astype(np.float64)
    d = np.hypot(p[..., 0] - goal.position[0], p[..., 1] - goal.position[1])
    k = np.clip(1.0 - (d / goal.radius) ** 2, 0.0, None) * in_goal(p, goal)
    return (w * k).sum(axis=1)


def search(tree: Tree, goal: GoalRegion, weights: Weights, *, root: int = 0,
           costs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
           allowed: np.ndarray | None = None) -> SearchResult | None:
    """Best path from `root` to a node in the goal region, or None when no node reaches it.

    `allowed` (bool mask) restricts candidates, e.g. to the subtree of a re-rooted search.
    """
    ct, ca, cr = costs if costs is not None else cost_to_come(tree)
    n = tree.n
    # only the RRT's own nodes: nodes the path simplifier appended belong to the searches that made them
    n = tree.built or n
    ok = in_goal(tree.state[:n], goal)
    if allowed is not None:
        ok &= allowed[:n]
    cand = np.flatnonzero(ok)
    if cand.size == 0:
        return None
    total, jt, ja, js, pg = totals(tree, cand, goal, weights, ct[cand] - ct[root], ca[cand] - ca[root],
                                   cr[cand] - cr[root])
    best = int(np.argmin(total))
    return result(tree, int(cand[best]), root, total[best], jt[best], ja[best], js[best], pg[best], int(cand.size))


def totals(tree: Tree, nodes: np.ndarray, goal: GoalRegion, weights: Weights, jt: np.ndarray, ja_path: np.ndarray,
           js: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(total, J1 s, J2, J3, Pr(goal)) of paths ending at goal-region `nodes`, given their summed node costs."""
    pg = goal_probability(tree, nodes, goal)
    pterm = pg if goal.term == "inside" else goal_closeness(tree, nodes, goal)
    ja = ja_path + (1.0 - pterm)
    total = weights.time * jt * TIME_SCALE + weights.accuracy * ja + weights.safety * js * SAFETY_SCALE
    return total, jt, ja, js, pg


def chain_costs(tree: Tree, nodes: np.ndarray, root: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Summed (time s, accuracy, risk) from `root` to each of `nodes` (which descend from it), by walking parents.

    Why: the path simplifier scores a few new paths without recomputing the whole tree's cost-to-come."""
    cur = np.asarray(nodes, np.int64).copy()
    ct, ca, cr = np.zeros(cur.size), np.zeros(cur.size), np.zeros(cur.size)
    live = cur != root
    while live.any():
        i = cur[live]
        ct[live] += tree.time[i]
        ca[live] += tree.acc[i]
        cr[live] += tree.risk[i]
        cur[live] = tree.parent[i]
        live = cur != root
    return ct, ca, cr


def result(tree: Tree, node: int, root: int, total: float, jt: float, ja: float, js: float, pg: float,
           candidates: int) -> SearchResult:
    path = [node]
    while path[-1] != root:
        path.append(int(tree.parent[path[-1]]))
    return SearchResult(node=node, path=tuple(reversed(path)), time_s=float(jt), accuracy=float(ja),
                        safety=float(js), total=float(total), goal_probability=float(pg), candidates=candidates)


def subtree_mask(tree: Tree, root: int) -> np.ndarray:
    """Bool mask of `root` and its descendants."""
    mask = np.zeros(tree.n, bool)
    mask[root] = True
    for level in tree.children_order()[tree.depth[root] + 1:]:
        mask[level] = mask[tree.parent[level]]
    return mask

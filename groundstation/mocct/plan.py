"""`plan_multi`: the fleet engineer's entry point — scenario in, joint steps of primitives out."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from groundstation.errors import BadInput
from groundstation.geometry import Point
from groundstation.mocct import geometry as geo
from groundstation.mocct.model import Options, Problem, build_problem
from groundstation.mocct.search import Progress, SearchLimit, SearchResult, anytime, best_first
from groundstation.mocct.space import Space, UnitMove
from groundstation.scenario import Scenario, load_scenario

ALGOS = ("exact", "basic", "ons", "anytime")
ANYTIME_DEFAULT_S = 10.0  # anytime's budget when no time_limit is given
# (phase, expanded states so far, best plan cost or None, certified lower bound or None)
PlanProgress = Callable[[str, int, "float | None", "float | None"], None]


UNCOMMITTED_BUDGET = 10  # uncommitted ONS (the last resort) stops after this many dive budgets


def ons_dive_after(n: int, m: int) -> int:
    """ONS's search budget before its greedy dive: linear in objects and robots (a bounded search)."""
    return 20 + 4 * (n + m)


@dataclass(frozen=True)
class Action:
    """One primitive of a unit's π: transit | transfer | dock | split (sites by id)."""

    robots: tuple[str, ...]
    op: str
    from_site: str
    to_site: str
    objects: tuple[str, ...]
    path: list[Point]
    cost: float = 0.0  # length this primitive adds to the unit's J (m)

    def to_json(self) -> dict:
        return {"robots": list(self.robots), "op": self.op, "from": self.from_site, "to": self.to_site,
                "objects": list(self.objects), "path": [list(p) for p in self.path], "cost": round(self.cost, 6)}


@dataclass(frozen=True)
class MultiPlan:
    cost: float
    expanded_states: int
    planning_time_s: float
    steps: list[list[Action]]
    final_sites: dict[str, str]  # object id -> goal id or its own start site (= object id)
    satisfied: bool
    sites: dict[str, Point] = field(default_factory=dict)  # site id -> (x, y)
    algo: str = "basic"
    mode: str = "both"
    combine: str = "max"
    lower_bound: float | None = None  # certified bound on the optimal cost (anytime/exact/basic)
    optimal: bool = False
    step_costs: list[float] = field(default_factory=list)
    bundles: list[dict[str, list[str]]] = field(default_factory=list)  # per state: site -> objects

    def site_position(self, site: str) -> Point:
        if site not in self.sites:
            raise BadInput(f"unknown site {site!r}; sites: {', '.join(self.sites)}")
        return self.sites[site]

    def to_json(self) -> dict:
        return {
            "cost": round(self.cost, 6), "expanded_states": self.expanded_states,
            "planning_time_s": round(self.planning_time_s, 4),
            "steps": [[a.to_json() for a in step] for step in self.steps],
            "step_costs": [round(c, 6) for c in self.step_costs],
            "final_sites": self.final_sites, "satisfied": self.satisfied, "algo": self.algo, "mode": self.mode,
            "combine": self.combine, "lower_bound": None if self.lower_bound is None else round(self.lower_bound, 6),
            "optimal": self.optimal, "sites": {k: list(v) for k, v in self.sites.items()},
        }


def plan_multi(
    scenario: Scenario | str | Path,
    algo: str = "basic",
    mode: str | None = None,
    time_limit: float | None = None,
    options: Options | None = None,
    max_expansions: int | None = None,
    progress: PlanProgress | None = None,
) -> MultiPlan:
    """Plan a multi-object task.  `exact` = uniform-cost search (optimal baseline), `basic` = A*
    (optimal: admissible h), `ons` = greedy commitment with a bounded search (fast, may cost more),
    `anytime` = ONS then branch and bound over the full model within `time_limit` (default 10 s),
    reporting the bound.  `progress(phase, expanded, best, bound)` is called once per expansion.

    Raises BadInput for a bad scenario/formula/mode and SearchLimit when the budget runs out before
    any plan exists (exact/basic: none until the optimum; ons/anytime: ONS's dive did not finish)."""
    try:
        return _plan_multi(scenario, algo, mode, time_limit, options, max_expansions, progress)
    except SearchLimit as exc:
        if time_limit is None or not str(exc).startswith("time limit"):
            raise
        raise SearchLimit(f"time limit {time_limit:g} s reached after {exc.expanded} expanded states",
                          exc.expanded, exc.bound) from None


def _plan_multi(scenario: Scenario | str | Path, algo: str, mode: str | None, time_limit: float | None,
                options: Options | None, max_expansions: int | None, progress: PlanProgress | None) -> MultiPlan:
    if algo not in ALGOS:
        raise BadInput(f"algorithm {algo!r} unknown; use one of {', '.join(ALGOS)}")
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    opts = options or Options()
    if not opts.ons_weight >= 1.0:
        raise BadInput(f"ons_weight must be >= 1, got {opts.ons_weight}")
    t0 = time.perf_counter()
    P = build_problem(sc, mode, options)
    full = Space(P, ons=False)
    if not full.alive(full.root()):
        raise BadInput(f"formula {P.formula.text!r} cannot be reached: some objects it needs cannot be towed "
                       f"(capacities C1={P.c1}, C2={P.c2}, mode {P.mode}); raise the capacities or change the mode")
    def report(phase: str, best: float | None, offset: int = 0) -> Progress | None:
        if progress is None:
            return None
        return lambda expanded, bound: progress(phase, offset + expanded, best, bound)

    def left() -> float | None:
        return None if time_limit is None else max(0.0, time_limit - (time.perf_counter() - t0))

    if algo == "exact":
        res = best_first(full, use_h=False, time_limit=left(), max_expansions=max_expansions,
                         progress=report("exact", None))
    elif algo == "basic":
        res = best_first(full, time_limit=left(), max_expansions=max_expansions, progress=report("basic", None))
    else:
        budget = ANYTIME_DEFAULT_S if time_limit is None else time_limit
        try:
            res = _ons(P, full, opts, left, max_expansions, report("ons", None))
        except SearchLimit as exc:
            if algo != "anytime" or str(exc).startswith("time limit"):
                raise
            # ONS's bounded search found nothing: anytime spends its budget on A* without an incumbent
            res = best_first(full, time_limit=max(0.0, budget - (time.perf_counter() - t0)),
                             max_expansions=max_expansions, progress=report("anytime", None, exc.expanded))
            if res is not None:
                res.expanded += exc.expanded
        else:
            if res is not None:
                res.optimal = False
                res.lower_bound = min(res.cost, full.h_refined(full.root()))  # admissible h of the full model
                if algo == "anytime":
                    remaining = max(0.0, budget - (time.perf_counter() - t0))
                    res = anytime(full, res, remaining, report("anytime", res.cost, res.expanded))
    if res is None:
        raise BadInput(f"no plan reaches formula {P.formula.text!r} with the {P.mode!r} mode and capacities "
                       f"C1={P.c1}, C2={P.c2} (transfers blocked by obstacles or clutter?)")
    return _to_plan(P, full, res, algo, time.perf_counter() - t0)


def _ons(P: Problem, full: Space, opts: Options, left: Callable[[], float | None], max_expansions: int | None,
         progress: Progress | None) -> SearchResult | None:
    """ONS (§4.4.2) as a greedy commitment: fix the cheapest satisfying arrangement, then a weighted A*
    over ONS's restricted successors with a budget linear in n + m, then a greedy dive.  If the
    arrangement is blocked (obstacles, clutter), commit again avoiding the moves no unit can make
    from the start; only then fall back to uncommitted ONS (same budget and dive)."""
    dive = ons_dive_after(P.n, P.m)
    tried: set[tuple[int, ...]] = set()
    for avoid in (frozenset(), _infeasible_moves(P, full)):
        try:
            target = _target(P, full, avoid)
        except ValueError:  # every satisfying arrangement needs a move no unit can make
            continue
        if target in tried:
            continue
        tried.add(target)
        res = best_first(Space(P, ons=True, target=target), weight=opts.ons_weight, time_limit=left(),
                         max_expansions=max_expansions, dive_after=dive, progress=progress)
        if res is not None:
            return res
    cap = UNCOMMITTED_BUDGET * dive if max_expansions is None else min(max_expansions, UNCOMMITTED_BUDGET * dive)
    try:
        return best_first(Space(P, ons=True), weight=opts.ons_weight, time_limit=left(), max_expansions=cap,
                          dive_after=dive, progress=progress)
    except SearchLimit as exc:
        if str(exc).startswith("time limit") or (max_expansions is not None and cap == max_expansions):
            raise
        raise SearchLimit(f"ONS found no plan within its bounded search ({exc.expanded} expanded states): its "
                          "committed arrangements are blocked; use --algo basic or anytime", exc.expanded) from None


def _infeasible_moves(P: Problem, full: Space) -> frozenset[tuple[int, int]]:
    """(object, goal index) pairs that no first transfer from the start can realise: the object's hook
    is cluttered or its segment blocked, and no skimmed group holding it reaches that goal."""
    root = full.root()
    bundles = full.bundles(root)
    sites = list(bundles)
    ok: set[tuple[int, int]] = set()
    goals = [P.goal_site(k) for k in range(len(P.goals))]
    if P.mode != "pair":
        for site in sites:
            if not P.working_clear((site,), [x for x in sites if x != site]):
                continue
            if not any(P.can_single(r, bundles[site]) for r in range(P.m)):
                continue
            ok |= {(i, k) for i in P.members(bundles[site]) for k, g in enumerate(goals) if not P.blocked[site, g]}
    if P.mode != "single" and P.m >= 2:
        for grp, g in full.pair_tasks(root, bundles, P.destinations()):
            if not P.is_goal(g) or all(P.blocked[b, g] for b in full.bases(grp)):
                continue
            k = g - P.n - P.m
            ok |= {(i, k) for x in grp for i in P.members(bundles[x])}
    return frozenset((i, k) for i in range(P.n) for k in range(len(P.goals)) if (i, k) not in ok)


def _target(P: Problem, space: Space, avoid: frozenset[tuple[int, int]] = frozenset()) -> tuple[int, ...]:
    """ONS commits to the satisfying arrangement with the least Σ object-to-goal distance (count table,
    else z3 Optimize); `avoid` (object, goal index) pairs get a prohibitive cost."""
    far = 1e6
    cost = {o: [0.0] + [far if (i, k) in avoid else float(P.D[i, P.goal_site(k)]) for k in range(len(P.goals))]
            for i, o in enumerate(P.objects)}
    arr = P.oracle.cheapest_arrangement(cost, space.layout(space.root()))
    if any((i, arr[o]) in avoid for i, o in enumerate(P.objects)):
        raise ValueError("every satisfying arrangement needs an infeasible move")
    return tuple(i if arr[o] < 0 else P.goal_site(arr[o]) for i, o in enumerate(P.objects))


def _to_plan(P: Problem, space: Space, res: SearchResult, algo: str, dt: float) -> MultiPlan:
    ids = P.site_ids
    steps = []
    costs = []
    for joint in res.moves:
        step: list[Action] = []
        for mv in joint:
            step.extend(_actions(P, mv))
        steps.append(step)
        costs.append(max(m.cost for m in joint) if P.combine == "max" else sum(m.cost for m in joint))
    final = res.states[-1]
    final_sites = {o: ids[site] for o, site in zip(P.objects, final.locs, strict=True)}
    bundles = [{ids[site]: [P.objects[i] for i in P.members(mask)] for site, mask in space.bundles(st).items()}
               for st in res.states]
    return MultiPlan(
        cost=res.cost, expanded_states=res.expanded, planning_time_s=dt, steps=steps, final_sites=final_sites,
        satisfied=space.satisfied(final), sites=P.positions(), algo=algo, mode=P.mode, combine=P.combine,
        lower_bound=res.lower_bound, optimal=res.optimal, step_costs=costs, bundles=bundles,
    )


def _actions(P: Problem, mv: UnitMove) -> list[Action]:
    ids, pos = P.site_ids, P.pos

    def pt(site: int) -> Point:
        return (float(pos[site, 0]), float(pos[site, 1]))

    names = tuple(P.robots[r] for r in mv.robots)
    base, goal = mv.sources[0], mv.goal
    out: list[Action] = []
    # SPLIT from a previous partner (the first primitive of π for a solo robot, eq 4.2)
    for r, start, partner in zip(mv.robots, mv.starts, mv.partners, strict=True):
        if partner >= 0 and partner not in mv.robots:
            out.append(Action((P.robots[r], P.robots[partner]), "split", ids[start], ids[start], (), [pt(start)],
                              P.split_cost))
    joined = len(mv.robots) == 2 and mv.partners[0] == mv.robots[1]
    if joined:
        out.append(Action(names, "transit", ids[mv.starts[0]], ids[base], (), [pt(mv.starts[0]), pt(base)],
                          float(P.D[mv.starts[0], base])))
    else:
        for r, start in zip(mv.robots, mv.starts, strict=True):
            out.append(Action((P.robots[r],), "transit", ids[start], ids[base], (), [pt(start), pt(base)],
                              float(P.D[start, base])))
        if len(mv.robots) == 2:
            out.append(Action(names, "dock", ids[base], ids[base], (), [pt(base)], P.dock_cost))
    objs = tuple(P.objects[i] for i in P.members(mv.mask))
    hull = geo.hull_polygon([pt(x) for x in mv.sources]) if len(mv.sources) > 1 else []
    path = [pt(base)]
    if hull:  # the base is a hull vertex: tour the hull once, back to the base, then tow to the goal
        start_i = min(range(len(hull)), key=lambda i: geo.dist(hull[i], pt(base)))
        path += hull[start_i + 1:] + hull[:start_i] + [pt(base)]
    path.append(pt(goal))
    perim = geo.hull_perimeter([pt(x) for x in mv.sources]) if len(mv.sources) > 1 else 0.0
    out.append(Action(names, "transfer", ids[base], ids[goal], objs, path, float(P.D[base, goal]) + perim))
    return out


# The execution planner's choice (task_setup.prepare, `tailbot sim` / `run`): A* is optimal but its joint
# actions grow as (units x sites)^m, so beyond two robots or eight objects one expansion can take
# seconds (a random 8-object, 4-car instance: 23 states in 60 s; 8 objects, 3 cars: 182 in 60 s);
# ONS answers those in < 0.1 s. A* that runs past BASIC_BUDGET s anyway falls back to ONS.
BASIC_MAX_OBJECTS = 8
BASIC_MAX_ROBOTS = 2
BASIC_BUDGET = 30.0


def execution_algo(sc: Scenario) -> str:
    """`basic` for instances A* answers quickly (<= 8 objects, <= 2 robots), `ons` otherwise."""
    small = len(sc.objects) <= BASIC_MAX_OBJECTS and len(sc.robots) <= BASIC_MAX_ROBOTS
    return "basic" if small else "ons"


def plan_for_execution(sc: Scenario, algo: str | None = None) -> MultiPlan:
    """The plan a run executes: `algo`, or `execution_algo`; A* over BASIC_BUDGET s falls back to ONS."""
    chosen = algo or execution_algo(sc)
    if algo is not None or chosen != "basic":
        return plan_multi(sc, algo=chosen)
    try:
        return plan_multi(sc, algo="basic", time_limit=BASIC_BUDGET)
    except SearchLimit:
        return plan_multi(sc, algo="ons")

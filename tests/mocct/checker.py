"""Independent replay of a MultiPlan against its scenario (does not use the planner's model code).

Checks: robots are where each primitive starts, pairs are docked before a pair transfer, every
site touched by a transfer gives up its whole bundle, skimmed sites lie within one tail length of
the base, capacities C1/C2 hold, the step costs add up to the plan cost, and the final arrangement
matches `final_sites`.
"""

from __future__ import annotations

import math

from groundstation.scenario import Scenario


def _len(path) -> float:
    return sum(math.dist(a, b) for a, b in zip(path, path[1:], strict=False))


def replay(plan, sc: Scenario, dock_cost: float, split_cost: float, staging: bool = False) -> dict[str, str]:
    pos = {o.id: tuple(o.pose[:2]) for o in sc.objects}
    pos |= {r.id: tuple(r.pose[:2]) for r in sc.robots}
    pos |= {g.id: tuple(g.position) for g in sc.goals}
    goals = {g.id for g in sc.goals}
    L = min(r.tail.length for r in sc.robots)
    where = {o.id: o.id for o in sc.objects}  # object -> site id
    robot_at = {r.id: r.id for r in sc.robots}
    partner: dict[str, str | None] = {r.id: None for r in sc.robots}
    total = 0.0
    for k, step in enumerate(plan.steps):
        unit_cost: dict[tuple[str, ...], float] = {}
        transit_legs: dict[tuple[str, ...], list[float]] = {}
        used: set[str] = set()
        split_now: set[tuple[str, str]] = set()
        for a in step:
            rs = tuple(a.robots)
            if a.op == "split":
                r1, r2 = rs
                already = (r1, r2) in split_now or (r2, r1) in split_now
                assert already or (partner[r1] == r2 and partner[r2] == r1), f"step {k}: split of undocked {rs}"
                partner[r1] = partner[r2] = None
                split_now.add((r1, r2))
                unit_cost[(r1,)] = unit_cost.get((r1,), 0.0) + split_cost
                continue
            if a.op == "transit":
                for r in rs:
                    assert robot_at[r] == a.from_site, f"step {k}: {r} transits from {a.from_site}, is at {robot_at[r]}"
                    robot_at[r] = a.to_site
                assert math.isclose(_len(a.path), math.dist(pos[a.from_site], pos[a.to_site]), abs_tol=1e-9)
                transit_legs.setdefault(rs, []).append(_len(a.path))
                continue
            if a.op == "dock":
                r1, r2 = rs
                assert robot_at[r1] == robot_at[r2] == a.from_site, f"step {k}: dock apart"
                assert partner[r1] is None and partner[r2] is None, f"step {k}: dock while docked elsewhere"
                partner[r1], partner[r2] = r2, r1
                unit_cost[rs] = unit_cost.get(rs, 0.0) + dock_cost
                continue
            assert a.op == "transfer", a.op
            assert not (set(rs) & used), f"step {k}: robot used twice"
            used |= set(rs)
            assert a.to_site in goals or (staging and a.to_site in where), f"step {k}: transfer to {a.to_site}"
            for r in rs:
                assert robot_at[r] == a.from_site, f"step {k}: {r} not at {a.from_site}"
            if len(rs) == 1:
                assert partner[rs[0]] is None, f"step {k}: solo transfer by a docked robot"
                assert len(a.objects) <= sc.task.capacity_single, f"step {k}: C1 exceeded"
            else:
                assert partner[rs[0]] == rs[1], f"step {k}: pair transfer by undocked robots"
                assert len(a.objects) <= sc.task.capacity_pair, f"step {k}: C2 exceeded"
            moved = set(a.objects)
            sites = {where[o] for o in moved}
            assert a.from_site in sites, f"step {k}: transfer from a site without objects"
            for site in sites:
                bundle = {o for o, s in where.items() if s == site}
                assert bundle <= moved, f"step {k}: bundle at {site} split"
                assert math.dist(pos[site], pos[a.from_site]) <= L + 1e-9, f"step {k}: {site} beyond tail length"
                assert site != a.to_site
            if len(rs) == 1:
                assert len(sites) == 1, f"step {k}: a solo robot hooks one bundle"
            for o in moved:
                where[o] = a.to_site
            for r in rs:
                robot_at[r] = a.to_site
            assert tuple(a.path[0]) == pos[a.from_site] and tuple(a.path[-1]) == pos[a.to_site]
            key = rs
            legs = transit_legs.get(rs, [])
            if len(rs) == 2 and not legs:
                legs = transit_legs.get((rs[0],), []) + transit_legs.get((rs[1],), [])
                legs = [max(legs) if sc.task.combine == "max" else sum(legs)] if legs else []
            c = sum(legs) + _len(a.path) + unit_cost.get(rs, 0.0)
            c += sum(unit_cost.get((r,), 0.0) for r in rs) if len(rs) == 2 else 0.0
            unit_cost[key] = c
        # robots left behind by a split partner become solo (they were charged nothing)
        costs = [v for kk, v in unit_cost.items() if set(kk) <= used and kk in unit_cost and
                 any(set(kk) == set(a.robots) for a in step if a.op == "transfer")]
        assert costs, f"step {k} moves nothing"
        step_cost = max(costs) if sc.task.combine == "max" else sum(costs)
        assert math.isclose(step_cost, plan.step_costs[k], rel_tol=1e-9, abs_tol=1e-9), (step_cost, plan.step_costs[k])
        total += step_cost
    assert math.isclose(total, plan.cost, rel_tol=1e-9, abs_tol=1e-9), (total, plan.cost)
    assert where == plan.final_sites
    return where


def at(where: dict[str, str], goal: str) -> set[str]:
    return {o for o, s in where.items() if s == goal}

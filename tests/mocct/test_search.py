"""Exact vs Basic vs ONS vs anytime on random instances (§4.5.1 set-up), replayed independently."""

from __future__ import annotations

import itertools
import math

import pytest

from groundstation.mocct import plan_multi
from groundstation.mocct.instances import random_scenario
from groundstation.mocct.model import build_problem
from groundstation.mocct.search import best_first
from groundstation.mocct.space import Space
from tests.mocct.checker import at, replay

CASES = [(n, seed) for n in (4, 5, 6) for seed in range(2)] + [(6, 2)]


def _f1(where, sc):
    pink = {o.id for o in sc.objects if {"PINK", "CYLINDER"} <= set(o.labels)}
    return pink <= at(where, "g1")


def _check(plan, sc):
    P = build_problem(sc, plan.mode)
    return replay(plan, sc, P.dock_cost, P.split_cost)


@pytest.mark.parametrize("n,seed", CASES)
def test_basic_matches_exact_and_ons_is_not_better(n, seed):
    sc = random_scenario(n, 2, seed=seed, c1=1, c2=3, tail=1.0)
    exact = plan_multi(sc, "exact")
    basic = plan_multi(sc, "basic")
    ons = plan_multi(sc, "ons")
    anyt = plan_multi(sc, "anytime", time_limit=20)
    assert math.isclose(basic.cost, exact.cost, rel_tol=1e-9), (basic.cost, exact.cost)
    assert basic.expanded_states <= exact.expanded_states
    assert ons.cost >= exact.cost - 1e-9
    assert anyt.cost <= ons.cost + 1e-9 and anyt.lower_bound <= exact.cost + 1e-9
    if anyt.optimal:
        assert math.isclose(anyt.cost, exact.cost, rel_tol=1e-9)
    for plan in (exact, basic, ons, anyt):
        assert plan.satisfied
        where = _check(plan, sc)
        assert _f1(where, sc)


@pytest.mark.parametrize("seed", range(3))
def test_both_never_worse_than_single_or_pair(seed):
    sc = random_scenario(5, 2, seed=10 + seed, c1=1, c2=3, tail=1.0)
    costs = {m: plan_multi(sc, "basic", mode=m) for m in ("single", "pair", "both")}
    assert costs["both"].cost <= costs["single"].cost + 1e-9
    assert costs["both"].cost <= costs["pair"].cost + 1e-9
    for plan in costs.values():
        _check(plan, sc)
    for a in itertools.chain.from_iterable(costs["single"].steps):
        assert len(a.robots) == 1 and a.op != "dock"
    for a in itertools.chain.from_iterable(costs["pair"].steps):
        assert a.op != "transfer" or len(a.robots) == 2


@pytest.mark.parametrize("seed", range(3))
def test_h_must_is_admissible_along_the_optimal_plan(seed):
    """h(s) <= optimal cost-to-go from s, for every state of an optimal plan (cost-to-go by Exact)."""
    sc = random_scenario(5, 2, seed=20 + seed, c1=1, c2=3, tail=1.0)
    P = build_problem(sc)
    space = Space(P)
    res = best_first(space, use_h=False)
    g = 0.0
    for state, joint in zip(res.states, res.moves + [()], strict=True):
        togo = res.cost - g
        assert space.h_cheap(state) <= togo + 1e-9
        assert space.h_refined(state) <= togo + 1e-9
        if joint:
            g += max(m.cost for m in joint)
    assert space.h_refined(space.root()) > 0  # the bound is informative, not trivially zero


def test_dissertation_heuristic_is_not_admissible_somewhere():
    """h_dissertation (Σ min distances) overestimates on some instance — which is why Basic does not use it."""
    found = False
    for seed in range(8):
        sc = random_scenario(5, 2, seed=seed, c1=1, c2=3, tail=1.0)
        space = Space(build_problem(sc))
        exact = best_first(space, use_h=False)
        if space.h_dissertation(space.root()) > exact.cost + 1e-9:
            found = True
            break
    assert found


def test_sum_combine_also_optimal():
    sc = random_scenario(5, 2, seed=3, combine="sum")
    exact, basic = plan_multi(sc, "exact"), plan_multi(sc, "basic")
    assert math.isclose(exact.cost, basic.cost, rel_tol=1e-9)
    _check(basic, sc)


def test_count_formula_prunes_and_is_satisfied():
    f = "NUM(g1) = 2 & COUNT(o: PINK(o) & AT(o, g1)) >= 1 & NUM(g2) >= 1"
    sc = random_scenario(5, 2, seed=4, goals=2, formula=f, pink_fraction=0.4)
    exact, basic = plan_multi(sc, "exact"), plan_multi(sc, "basic")
    assert math.isclose(exact.cost, basic.cost, rel_tol=1e-9)
    where = _check(basic, sc)
    pink = {o.id for o in sc.objects if "PINK" in o.labels}
    assert len(at(where, "g1")) == 2 and at(where, "g1") & pink and at(where, "g2")


@pytest.mark.parametrize("seed", range(2))
def test_staging_model_basic_matches_exact(seed):
    """Transfers to any object site (the dissertation's X_j ∈ 𝒳): still optimal, never worse."""
    from groundstation.mocct import Options

    sc = random_scenario(3, 2, seed=30 + seed, c1=1, c2=3, tail=1.0)
    opt = Options(staging=True)
    exact, basic = plan_multi(sc, "exact", options=opt), plan_multi(sc, "basic", options=opt)
    assert math.isclose(exact.cost, basic.cost, rel_tol=1e-9)
    assert exact.cost <= plan_multi(sc, "exact").cost + 1e-9
    P = build_problem(sc, options=opt)
    where = replay(basic, sc, P.dock_cost, P.split_cost, staging=True)
    assert _f1(where, sc)


@pytest.mark.parametrize("m,seed", [(3, 0), (4, 1)])
def test_more_robots_basic_matches_exact(m, seed):
    """Robot symmetry reduction (interchangeable unit sets, canonical keys) keeps optimality with m > 2."""
    sc = random_scenario(4, m, seed=40 + seed, c1=1, c2=3, tail=1.0)
    exact, basic, ons = plan_multi(sc, "exact"), plan_multi(sc, "basic"), plan_multi(sc, "ons")
    assert math.isclose(exact.cost, basic.cost, rel_tol=1e-9)
    assert ons.cost >= exact.cost - 1e-9
    for plan in (exact, basic, ons):
        _check(plan, sc)
    nosym = plan_multi(sc, "basic", options=__import__("groundstation.mocct", fromlist=["Options"]).Options(
        symmetric=False))
    assert math.isclose(nosym.cost, basic.cost, rel_tol=1e-9)

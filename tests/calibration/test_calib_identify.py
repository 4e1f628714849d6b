"""`tailbot calibrate identify`: Brent's method on a campaign mean, with clear refusals."""

from __future__ import annotations

import pytest

from calibration import identify as ident
from calibration.fit import RunRecord
from calibration.runner import EXECUTORS, ExecutorOptions, register_executor
from groundstation.errors import BadInput


class Linear:
    """x = 50 − 40·mu cm (+ a per-seed wobble the common seeds cancel): a stand-in for a drag campaign."""

    def __init__(self, mu: float, fail_above: float = 9.0) -> None:
        self.mu, self.fail_above = mu, fail_above

    def __call__(self, index: int, seed: int) -> RunRecord:
        if self.mu > self.fail_above:
            return RunRecord(index, seed, None, ok=False, reason="object never moved")
        wobble = (seed % 7 - 3) * 0.1
        return RunRecord(index, seed, (50 - 40 * self.mu + wobble, 2.0, -5.0))


@pytest.fixture
def linear():
    register_executor("linear-test", lambda o: Linear(o.params.get("mu", 0.6655), o.params.get("fail_above", 9.0)))
    yield
    EXECUTORS.pop("linear-test", None)


def _make(**fixed):
    return ident.executor_maker("linear-test", "U1", "mu", scenario=None, model=None, fixed=fixed)


def test_identify_finds_the_parameter_that_gives_the_target(linear):
    res = ident.identify(_make(), param="mu", component="x", target=38.8, lo=0.05, hi=0.8, runs=5, xtol=1e-4)
    wobble = sum((ident.run_seed(1, k) % 7 - 3) * 0.1 for k in range(5)) / 5
    assert res.value == pytest.approx((50 + wobble - 38.8) / 40, abs=2e-4)
    assert res.achieved.component("x") == pytest.approx(38.8, abs=0.01)
    assert res.achieved.used == 5 and len(res.evaluations) >= 3
    assert [e.value for e in res.evaluations] == sorted(e.value for e in res.evaluations)


def test_distance_component_and_y(linear):
    res = ident.identify(_make(), param="mu", component="dist", target=30.0, lo=0.0, hi=1.0, runs=3)
    assert res.achieved.component("dist") == pytest.approx(30.0, abs=0.05)
    with pytest.raises(BadInput, match="outside what mu in"):
        ident.identify(_make(), param="mu", component="y", target=5.0, lo=0.0, hi=1.0, runs=3)


def test_a_target_outside_the_range_is_refused_with_both_ends(linear):
    with pytest.raises(BadInput, match=r"outside what mu in \[0.1, 0.5\] gives \(4[56].\d+ to [23]\d.\d+ cm\); widen"):
        ident.identify(_make(), param="mu", component="x", target=60.0, lo=0.1, hi=0.5, runs=3)


def test_failed_runs_at_an_end_of_the_range_are_named(linear):
    with pytest.raises(BadInput, match=r"mu = 0.8: fewer than 2 of 3 runs succeeded \(3 rejected\); narrow"):
        ident.identify(_make(fail_above=0.7), param="mu", component="x", target=30.0, lo=0.1, hi=0.8, runs=3)


@pytest.mark.parametrize("kw, words", [
    ({"component": "theta"}, "x, y, dist"),
    ({"lo": 0.5, "hi": 0.1}, "LO < HI"),
    ({"runs": 1}, "at least 2 runs"),
    ({"target": float("nan")}, "finite"),
])
def test_bad_arguments_are_named(linear, kw, words):
    args = {"param": "mu", "component": "x", "target": 30.0, "lo": 0.1, "hi": 0.5, "runs": 3, **kw}
    with pytest.raises(BadInput, match=words):
        ident.identify(_make(), **args)


def test_executor_maker_refusals(linear):
    with pytest.raises(BadInput, match="--mu fixes the parameter being identified"):
        _make(mu=0.3)
    with pytest.raises(BadInput, match="use mu, mass or physics.NAME"):
        ident.executor_maker("linear-test", "U1", "colour", scenario=None, model=None, fixed={})
    with pytest.raises(BadInput, match="physics constants are identified with --executor world"):
        ident.executor_maker("linear-test", "U1", "physics.mu_tail", scenario=None, model=None, fixed={})
    with pytest.raises(BadInput, match="identify simulates"):
        ident.executor_maker("no-such", "U1", "mu", scenario=None, model=None, fixed={})
    with pytest.raises(BadInput, match="COMPONENT=CM"):
        ident._parse_target("38.8")
    assert isinstance(_make()(0.3), Linear) and EXECUTORS["linear-test"](ExecutorOptions("U1")).mu == 0.6655


def test_physics_constants_reach_the_world_executor():
    make = ident.executor_maker("world", "U1", "physics.mu_tail", scenario=None, model=None, fixed={"mass": 23.0})
    ex = make(0.4)
    assert ex.physics.mu_tail == 0.4 and ex.obj.mass == pytest.approx(0.023)
    with pytest.raises(BadInput, match="unknown parameter 'nope'"):
        ident.executor_maker("world", "U1", "physics.nope", scenario=None, model=None, fixed={})(0.4)

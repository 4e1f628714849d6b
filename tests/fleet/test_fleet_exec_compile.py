"""The multi executive compiles a step beside the loop on the wall clock (issue 30), inline in the HIL."""

from __future__ import annotations

import time

import pytest
from test_fleet_fence import _executive

from groundstation.fleet.actions import CompiledAction
from groundstation.mocct import recipes as R


def _wave():
    return [[CompiledAction("transit", {"r1": R.transit((0.0, 0.0, 0.0), (1.0, 0.0), 77)}, None)]]


def test_a_threaded_compile_lets_the_loop_go_on_then_dispatches():
    ex, fleet, events = _executive()
    ex.jobs, ex.compile_in_thread = [], True

    def slow():
        time.sleep(0.3)
        return _wave()

    assert ex._compile(0.0, slow) is True and ex.state == "compiling"
    ex.update(0.05, {}, {})                                  # the loop goes on: nothing dispatched yet
    assert fleet.dispatcher.jobs == [] and ex.state == "compiling"
    time.sleep(0.5)
    ex.update(1.0, {}, {})
    assert ex.state == "running" and [j.script.script_id for j in fleet.dispatcher.jobs] == [77]
    assert ("compiling", {"step": 0}) in events


def test_inline_compile_by_default_and_errors_reach_the_loop():
    ex, fleet, _ = _executive()
    ex.jobs = []
    assert ex._compile(0.0, _wave) is False and ex._waves and ex.state == "running"
    ex.compile_in_thread = True

    def bad():
        raise ValueError("no room to dock")

    ex._compile(0.0, bad)
    time.sleep(0.1)
    with pytest.raises(ValueError, match="no room to dock"):
        ex.update(0.2, {}, {})


def test_a_threaded_replan_hands_the_new_plan_to_the_next_cycle():
    from types import SimpleNamespace

    ex, fleet, events = _executive()
    ex.compile_in_thread, ex.k, ex.state = True, 2, "idle"
    new = SimpleNamespace(steps=[["a"], ["b"]])
    assert ex._offload(0.0, "replanning", lambda: new, ex._replan_done) is True and ex.state == "replanning"
    time.sleep(0.1)
    ex._compiled(0.2)
    assert ex.plan is new and ex.k == 0 and ex.state == "idle" and ex._replanned
    assert ("replan", {"step": 2, "steps": 2}) in events


def test_the_run_is_done_once_the_formula_holds_after_a_step():
    """A re-plan from the tracked world moves delivered objects again (it knows no delivered state):
    once the formula holds after a step, the run ends, whatever steps the plan has left."""
    from types import SimpleNamespace

    ex, fleet, _ = _executive()
    ex.state, ex.k, ex.plan = "idle", 1, SimpleNamespace(steps=[["s1"], ["dock again"]], bundles=None)
    at = {"o1": (-0.8, 0.0), "o2": (-0.7, 0.05), "o3": (-0.85, -0.1), "o4": (0.3, 1.5), "o5": (0.3, -1.5)}
    poses = {"r1": (0.0, 1.0, 0.0), "r2": (0.0, -1.0, 0.0)} | {o: (x, y, 0.0) for o, (x, y) in at.items()}
    ex.update(10.0, poses, {k: True for k in poses})
    assert ex.done and ex.out.success and fleet.dispatcher.jobs == []

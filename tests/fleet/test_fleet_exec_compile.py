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


def _used_up(o2_at: tuple[float, float]):
    """paper_split's executive after its plan's last step, o2 at `o2_at`, the other objects in their goals."""
    from types import SimpleNamespace

    ex, fleet, events = _executive()
    sites = {"g1": (-0.8, 0.0), "g2": (0.3, 1.5), "g3": (0.3, -1.5)}
    bundles = [None, {"g1": ("o1", "o2", "o3"), "g2": ("o4",), "g3": ("o5",)}]
    ex.state, ex.k = "idle", 1
    ex.plan = SimpleNamespace(steps=[["s1"]], bundles=bundles, sites=sites)
    replans = []
    ex.replan = lambda world: replans.append(world) or SimpleNamespace(steps=[[]], bundles=None, sites=sites)
    at = {"o1": (-0.8, 0.0), "o2": o2_at, "o3": (-0.85, -0.1), "o4": (0.3, 1.5), "o5": (0.3, -1.5)}
    poses = {"r1": (0.0, 1.0, 0.0), "r2": (0.0, -1.0, 0.0)} | {o: (x, y, 0.0) for o, (x, y) in at.items()}
    return ex, replans, poses, events


def test_a_used_up_plan_without_the_formula_replans_while_replans_are_left():
    """Soak run 14 (paper_fig4_6): the plan's steps were done, o2 lay 0.31 m from its goal (outside its
    0.30 m circle, inside the old fixed 0.35 m divergence tolerance), and the run ended "formula does
    not hold" with every re-plan left. Now the executive re-plans from the tracked world."""
    ex, replans, poses, events = _used_up((-0.8 + 0.31, 0.0))
    assert ex._diverged(poses)                               # outside g1's arrival circle: off the plan
    ex.compile_in_thread = True                              # the re-plan beside the loop: the cycle returns
    ex.update(10.0, poses, {k: True for k in poses})
    assert ex.state == "replanning" and not ex.done and ex.out.replans == 1
    time.sleep(0.1)
    ex._compiled(10.2)
    assert len(replans) == 1 and ex.k == 0 and ("replan", {"step": 1, "steps": 1}) in events


def test_a_used_up_plan_ends_once_the_replans_are_spent():
    ex, replans, poses, _ = _used_up((-0.8 + 0.31, 0.0))
    ex.out.replans = ex.cfg.max_replans
    ex.update(10.0, poses, {k: True for k in poses})
    assert replans == [] and ex.done and not ex.out.success
    assert ex.out.reason == "plan finished but the formula does not hold"


def test_an_object_inside_its_goal_circle_has_not_diverged():
    ex, _, poses, _ = _used_up((-0.8 + 0.29, 0.0))
    assert not ex._diverged(poses)

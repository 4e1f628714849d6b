"""Cars that move at once do not meet (groundstation/fleet/traffic.py, called by fleet.actions.compile_step)."""

from __future__ import annotations

import itertools

from groundstation.fleet import scripts as FS
from groundstation.fleet.actions import StepContext, compile_step
from groundstation.fleet.traffic import meets, passes, timed_path, waves_needed
from groundstation.mocct import plan_multi
from groundstation.mocct.plan import Action
from groundstation.scenario import load_scenario


def _ctx(objects=None) -> StepContext:
    return StepContext(objects=objects or {}, arena_half=(2.5, 2.5), tail_length={})


def _ids():
    c = itertools.count(1)
    return lambda: next(c)


def _transit(car: str, to: tuple[float, float]) -> Action:
    return Action((car,), "transit", car, "x", (), [(0.0, 0.0), to], 0.0)


def _units_apart(out, poses) -> bool:
    """In every wave, no two cars' timed paths meet."""
    for w in range(waves_needed(out)):
        paths = {c: timed_path(poses[c], [ca.scripts[c] for ca in out if c in ca.scripts and ca.wave == w])
                 for ca in out if ca.wave == w for c in ca.scripts}
        if any(meets(paths[a], paths[b]) for a, b in itertools.combinations(sorted(paths), 2)):
            return False
    return True


def test_crossing_transits_run_in_turn():
    """r1 drives west->east and r2 south->north through the same point at the same time: one waits."""
    poses = {"r1": (-1.2, 0.0, 0.0), "r2": (0.0, -1.2, 1.5708)}
    step = [_transit("r1", (1.2, 0.0)), _transit("r2", (0.0, 1.2))]
    out = compile_step(step, poses, {"r1": 1, "r2": 2}, _ids(), _ctx())
    a, b = (timed_path(poses[c], [ca.scripts[c] for ca in out if c in ca.scripts]) for c in ("r1", "r2"))
    assert meets(a, b)                                 # as planned they would collide at the origin
    assert sorted(ca.wave for ca in out) == [0, 1]
    assert _units_apart(out, poses)


def test_parallel_transits_run_together():
    poses = {"r1": (-1.2, 0.5, 0.0), "r2": (-1.2, -0.5, 0.0)}
    step = [_transit("r1", (1.2, 0.5)), _transit("r2", (1.2, -0.5))]
    out = compile_step(step, poses, {"r1": 1, "r2": 2}, _ids(), _ctx())
    assert [ca.wave for ca in out] == [0, 0]


def test_a_car_does_not_drive_through_a_standing_one():
    """r2 has nothing to do this step and stands on r1's line: r1's path is checked against it."""
    poses = {"r1": (-1.2, 0.0, 0.0), "r2": (1.3, 0.0, 0.0)}
    out = compile_step([_transit("r1", (1.2, 0.0))], poses, {"r1": 1, "r2": 2}, _ids(), _ctx())
    path = timed_path(poses["r1"], [out[0].scripts["r1"]])
    assert passes(path, poses["r2"])                  # a lone unit has no one to wait for: reported, not staggered
    assert [ca.wave for ca in out] == [0]


def test_meeting_needs_the_same_time():
    a = timed_path((-1.0, 0.0, 0.0), [])
    b = a.copy()
    b[:, 0] += 100.0                                   # the same spot 100 s later
    assert meets(a, a) and not meets(a, b)


def test_paper_f3_first_step_from_the_depot_keeps_cars_apart():
    """The four cars leave the depot at g1 for their first transfers: every wave's cars keep apart."""
    sc = load_scenario("paper_f3")
    plan = plan_multi(sc, algo="ons")
    poses = {r.id: r.pose for r in sc.robots}
    ctx = StepContext(objects={o.id: o.pose[:2] for o in sc.objects}, arena_half=(2.5, 2.5),
                      tail_length={r.id: r.tail.length for r in sc.robots})
    out = compile_step(plan.steps[0], poses, {r.id: i + 1 for i, r in enumerate(sc.robots)}, _ids(), ctx,
                       FS.CarLimits())
    assert {c for ca in out for c in ca.scripts} == set(poses)
    assert _units_apart(out, poses)


def test_the_car_standing_in_the_way_goes_first():
    """r2 stands on r1's line and leaves northwards: r1 must wait for it, not take the first turn and drive
    through it (the greedy first-come order gave r1 the first turn; random instance seed 13 in the HIL)."""
    poses = {"r1": (-1.2, 0.0, 0.0), "r2": (0.0, 0.0, 1.5708)}
    step = [_transit("r1", (1.2, 0.0)), _transit("r2", (0.0, 1.5))]
    out = compile_step(step, poses, {"r1": 1, "r2": 2}, _ids(), _ctx())
    wave = {next(iter(ca.scripts)): ca.wave for ca in out}
    assert wave["r2"] < wave["r1"]
    r1 = timed_path(poses["r1"], [ca.scripts["r1"] for ca in out if "r1" in ca.scripts])
    assert passes(r1, poses["r2"])                     # why it waits: its line runs through r2's start

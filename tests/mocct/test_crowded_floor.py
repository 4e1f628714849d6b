"""Recipes for a crowded floor (§4.5.1's random instances in the HIL): where a car parks after its
delivery, cars that touch back off first, and a dock spot when no spot keeps dock_keep from every object."""

from __future__ import annotations

import math

import numpy as np

from groundstation.mocct import docking as D
from groundstation.mocct import recipes as R
from groundstation.planning import validity as V
from protocol import script as S


def test_a_delivering_car_parks_off_the_objects_still_to_hook() -> None:
    pose = (0.0, 0.0, 0.0)                          # after the unwind, facing +x
    far = R.park_distance(pose, 1.4, 0.5, V.Clearance((2.5, 2.5), margin=0.45))
    assert far == 1.4                               # nothing in the way: the longest drive (tail end clear)
    # an object waiting 1.45 m ahead: the longest drive ends 5 cm from it, inside its hook's circle
    clear = V.Clearance((2.5, 2.5), margin=0.45, avoid=((1.45, 0.0, 0.275),))
    d = R.park_distance(pose, 1.4, 0.5, clear)
    assert 1.45 - d >= 0.275 + R.PARK_EXTRA - 1e-9
    # the fence comes first: never park outside it to keep off an object
    wall = V.Clearance((2.5, 2.5), margin=0.45, avoid=((0.6, 0.0, 0.275),))
    d = R.park_distance((1.0, 0.0, 0.0), 1.4, 0.5, wall)
    assert 1.0 + d <= 2.5 - 0.45 + 1e-9
    # ... and keep room to turn: facing the wall, the car stops PARK_WALL short of the fence margin
    d = R.park_distance((0.5, 0.0, 0.0), 1.4, 0.5, V.Clearance((2.5, 2.5), margin=0.45))
    assert 0.5 + d <= 2.5 - 0.45 - R.PARK_WALL + 1e-9


def test_transfer_drive_off_ends_clear_of_a_waiting_object() -> None:
    goal, bundle = (0.0, 0.0), (-1.0, 0.0)
    lim, geo = R.CarLimits(), R.TowGeometry(tail_length=1.0, wind_radius=0.233)
    free = R.transfer((-1.8, 0.0, 0.0), bundle, goal, 1, lim, geo, clear=V.Clearance((2.5, 2.5), margin=0.45))
    end = free.poses[-1]
    waiting = (end[0], end[1])                      # put an object where the car would have parked
    clear = V.Clearance((2.5, 2.5), margin=0.45, avoid=((waiting[0], waiting[1], 0.275),))
    parked = R.transfer((-1.8, 0.0, 0.0), bundle, goal, 1, lim, geo, clear=clear).poses[-1]
    assert math.dist(parked[:2], waiting) > math.dist(end[:2], waiting) + 0.3


def test_touching_cars_back_off_the_one_facing_the_other() -> None:
    nose_to_nose = {"r1": (0.0, 0.0, 0.0), "r2": (0.25, 0.0, math.pi)}
    assert sorted(R.jammed(nose_to_nose)) == ["r1", "r2"]
    behind = {"r1": (0.0, 0.0, 0.0), "r2": (0.25, 0.0, 0.0)}        # r1 drove into r2's back
    assert R.jammed(behind) == ["r1"]
    assert R.jammed({"r1": (0.0, 0.0, 0.0), "r2": (0.47, 0.0, math.pi)}) == []     # a depot row apart
    assert R.jammed({"r1": (0.0, 0.0, 0.0), "r2": (0.0, 0.28, 0.0)}) == []         # abreast: not ahead
    assert R.jammed(nose_to_nose, [("r2", "r1")]) == []                             # a docked pair
    comp = R.back_off((0.0, 0.0, 0.0), 7)
    (seg,) = comp.script.segments
    assert seg.kind == S.LINE and seg.speed < 0 and comp.script.script_id == 7
    assert math.dist(comp.poses[-1][:2], (-R.JAM_BACK, 0.0)) < 1e-6


def test_a_crowded_floor_still_gives_a_dock_spot_with_the_most_room() -> None:
    geo = R.TowGeometry(tail_length=1.0)
    # a 0.45 m lattice over the 3 m region: no footprint keeps 0.4 m from every object there
    g = np.arange(-1.35, 1.36, 0.45)
    objs = tuple((float(x), float(y)) for x in g for y in g)
    a = D.choose_dock(((-1.0, -1.9, 0.0), (1.0, -1.9, 0.0)), (0.0, -1.5, 0.0), objs, (2.5, 2.5), 1.0, geo)
    fp = D.dock_footprint(a, 1.0, geo)
    assert abs(fp).max() <= 2.5 - geo.wall_margin + 1e-9    # inside the fence all the same
    gap = min(math.dist(p, o) for p in fp for o in objs)
    assert gap < geo.dock_keep                               # the relaxed case


def test_the_first_of_two_deliveries_into_one_goal_parks_off_the_second_tow_line() -> None:
    """Two cars tow into g1 in turn: the first parks off the line the second tows along afterwards."""
    import itertools

    from groundstation.fleet import scripts as FS
    from groundstation.fleet.actions import TOW_LANE, StepContext, compile_step
    from groundstation.mocct.instances import _point_seg
    from groundstation.mocct.plan import Action

    goal = (0.0, -0.8)
    objs = {"o1": (-1.0, 0.6), "o2": (-1.84, -0.11)}      # o2 -> g1 runs through where r1 would park
    poses = {"r1": (-1.4, 1.0, 0.0), "r2": (1.4, 0.3, math.pi)}
    step = [Action(("r1",), "transfer", "o1", "g1", ("o1",), [objs["o1"], goal], 0.0),
            Action(("r2",), "transfer", "o2", "g1", ("o2",), [objs["o2"], goal], 0.0)]
    ctx = StepContext(objects=objs, arena_half=(2.5, 2.5), tail_length={"r1": 1.0, "r2": 1.0})
    c = itertools.count(1)
    out = compile_step(step, poses, {"r1": 1, "r2": 2}, lambda: next(c), ctx, FS.CarLimits(),
                       R.TowGeometry(tail_length=1.0, wind_radius=0.233))
    first = max((ca for ca in out if "r1" in ca.scripts), key=lambda ca: ca.wave)
    park = np.array(first.scripts["r1"].poses[-1][:2])
    # without the lane it parks on the line (o2 was put there); the drive-off runs on one heading, so it
    # gets as far off the line as that heading allows (here 0.21 m of TOW_LANE's 0.35 m)
    assert 0.15 <= _point_seg(park, np.array(objs["o2"]), np.array(goal)) < TOW_LANE


def test_release_lets_go_where_the_car_stands() -> None:
    comp = R.release((0.0, 0.0, 0.0), 9)
    kinds = [s.kind for s in comp.script.segments]
    assert kinds[0] == S.HOOK and comp.script.segments[0].arg == 0          # disarm first
    assert kinds[1] == S.LINE and comp.script.segments[1].speed < 0          # reverse: the buckle opens
    assert kinds[2] == S.ARC and comp.script.segments[2].arg < 0             # unwind against the CCW winding
    assert kinds[3] == S.LINE and comp.script.segments[3].speed > 0
    assert len(comp.poses) == len(kinds) == len(comp.phases)


def test_a_transfer_whose_objects_already_lie_in_the_goal_is_not_driven() -> None:
    """A re-plan from the tracked world "transfers" an object already inside its goal for almost nothing:
    that transfer (and the transit and dock leading to it) is dropped, the rest of the step kept."""
    from groundstation.executive_multi import already_delivered
    from groundstation.mocct.plan import Action
    from groundstation.scenario import load_scenario

    sc = load_scenario("paper_f2")                      # g1 at (0, 0), radius 0.30
    step = [Action(("r1",), "transit", "r1", "o1", (), [(-0.6, 1.6), (0.1, 0.05)], 0.0),
            Action(("r1",), "transfer", "o1", "g1", ("o1",), [(0.1, 0.05), (0.0, 0.0)], 0.0),
            Action(("r2",), "transit", "r2", "o4", (), [(0.6, -1.6), (1.3, -0.8)], 0.0),
            Action(("r2",), "transfer", "o4", "g1", ("o4",), [(1.3, -0.8), (0.0, 0.0)], 0.0)]
    poses = {"o1": (0.1, 0.05, 0.0), "o4": (1.3, -0.8, 0.0)}
    rest, done = already_delivered(sc, step, poses)
    assert [a.objects for a in done] == [("o1",)]
    assert rest == step[2:]
    pair = [Action(("r1",), "transit", "r1", "o1", (), [(0.0, 0.0)], 0.0),
            Action(("r2",), "transit", "r2", "o1", (), [(0.0, 0.0)], 0.0),
            Action(("r1", "r2"), "dock", "o1", "o1", (), [(0.0, 0.0)], 0.0),
            Action(("r1", "r2"), "transfer", "o1", "g1", ("o1", "o4"), [(0.0, 0.0)], 0.0)]
    assert already_delivered(sc, pair, poses) == (pair, [])        # o4 is not in g1 yet: the pair goes
    moved = {**poses, "o4": (-0.1, -0.1, 0.0)}
    assert already_delivered(sc, pair, moved) == ([], [pair[3]])

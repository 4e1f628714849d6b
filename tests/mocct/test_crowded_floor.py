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

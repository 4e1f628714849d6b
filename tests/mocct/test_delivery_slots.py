"""Delivery slots (issue 33, the random family): one goal receives many single-car tows, and a later tow
must not drive through what is already delivered (measured: 38 of 62 exits of delivered objects from their
goal happened during a later tow, the towing car within 0.2 m)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from groundstation.fleet import actions as A
from groundstation.fleet import scripts as FS
from groundstation.geometry import wrap
from groundstation.mocct import recipes as R
from groundstation.planning import validity as V

GEO = R.TowGeometry(tail_length=1.0, wind_radius=0.233)
LAG = R.tow_lag(GEO)                                 # 0.55 m with a 1 m tail
FENCE = V.Clearance((2.135, 2.135), margin=0.2)
GOAL = (0.0, 0.0)
# four bundles round one goal, 1.2 m out, from the south, north-east, west and south-east
BUNDLES = [(0.0, -1.2), (0.85, 0.85), (-1.2, 0.1), (0.9, -0.8)]


def _car_path(comp: FS.Compiled, start: tuple[float, float, float]) -> np.ndarray:
    """The car's nominal centre line from the start of its tow to the end of the script."""
    k = comp.phases.index("tow")
    seg_start = comp.poses[k - 1]
    tail = FS.Compiled(type(comp.script)(comp.script.script_id, list(comp.script.segments[k:])), comp.poses[k:],
                       0.0, comp.phases[k:])
    return FS.sample_script(seg_start, tail.script)[:, :2]


def _gap(path: np.ndarray, pts: list[tuple[float, float]]) -> float:
    if not pts:
        return math.inf
    q = np.asarray(pts, float)
    return float(np.min(np.hypot(path[:, None, 0] - q[None, :, 0], path[:, None, 1] - q[None, :, 1])))


def _fill(bundles):
    done: list[tuple[float, float]] = []
    slots = []
    for b in bundles:
        slot = R.delivery_slot(b, GOAL, tuple(done), LAG, fence=FENCE, geo=GEO)
        slots.append(slot)
        done.append(slot.point)
    return slots


def test_tows_into_one_goal_keep_clear_of_the_earlier_ones() -> None:
    slots = _fill(BUNDLES)
    for k, s in enumerate(slots):
        if k < 3:
            assert s.clear, f"delivery {k + 1}: nearest delivered object {s.gap:.3f} m from the car's way"
        else:   # the fourth finds no lane 0.2 m clear here: the widest one, the car's body (0.065 m half
            # width) still passing the objects (0.075 m radius) without touching them on its nominal line
            assert s.gap >= 0.065 + 0.075, f"delivery {k + 1}: {s.gap:.3f} m"
        # the bundle lies wholly inside the goal (0.30 m), within an object radius of its slot
        assert math.dist(s.point, GOAL) <= 0.30 - 0.075 + 1e-9
    # the compiled transfers drive where the slots say: every car's tow and unhook keep 0.2 m (car half
    # width + object radius + tracking) off every object delivered before it
    lim = FS.CarLimits()
    for k, (b, s) in enumerate(zip(BUNDLES, slots, strict=True)):
        start = (b[0] * 1.6, b[1] * 1.6, 0.0)
        comp = R.transfer(start, b, s.point, 1, lim, GEO, via=s.via)
        assert _gap(_car_path(comp, start), [t.point for t in slots[:k]]) >= min(s.gap, R.DELIVERY_CLEAR) - 0.02


def test_the_old_straight_tow_through_the_goal_shoves_the_earlier_ones() -> None:
    # what the tow did before (recipes.delivery_point, kept): straight from the bundle through a point
    # shifted <= 0.22 m across its line;
    # compiled, the cars' tows and unhooks run over what is already there (a car centre within 0.14 m of
    # an object centre touches it), the slots' do not
    lim = FS.CarLimits()

    def worst(points, vias):
        w = math.inf
        for k, (b, p, v) in enumerate(zip(BUNDLES, points, vias, strict=True)):
            start = (b[0] * 1.6, b[1] * 1.6, 0.0)
            comp = R.transfer(start, b, p, 1, lim, GEO, via=v)
            w = min(w, _gap(_car_path(comp, start), list(points[:k])))
        return w

    old: list[tuple[float, float]] = []
    for b in BUNDLES:
        old.append(R.delivery_point(b, GOAL, tuple(old), LAG))
    slots = _fill(BUNDLES)
    assert worst(old, [()] * len(old)) < 0.065 + 0.075
    assert worst([s.point for s in slots], [s.via for s in slots]) >= 0.065 + 0.075


def test_a_turned_tow_runs_straight_long_enough_for_the_bundle_to_trail_on_its_line() -> None:
    slots = _fill(BUNDLES)
    turned = [(b, s) for b, s in zip(BUNDLES, slots, strict=True) if s.via]
    assert turned, "this goal needs at least one tow that turns onto a free lane"
    for b, s in turned:
        w = R.wind_end(b, R.heading_to(b, s.via[0]), GEO.wind_radius)   # the tow starts where the winding ends
        way = [w, *s.via]
        turn = abs(wrap(s.heading - R.heading_to(way[-2], way[-1])))    # the last turn, onto the lane
        run = math.dist(s.via[-1], s.point)
        assert turn <= 2 * math.pi / 3 + 1e-9
        assert run >= R.turn_run(turn, LAG, 0.075) - 1e-9
        for a, c in zip(way[:-1], way[1:], strict=True):
            assert math.dist(a, c) >= LAG                 # the bundle trails straight behind at every turn
        # tractrix: after that run the bundle's offset off the new line is within an object radius
        a = 2 * math.atan(math.tan(turn / 2) * math.exp(-(run + LAG) / LAG))
        assert LAG * math.sin(a) <= 0.075 + 1e-9
    comp = R.transfer((-2.0, 0.0, 0.0), turned[0][0], turned[0][1].point, 1, FS.CarLimits(), GEO,
                      via=turned[0][1].via)
    tows = [seg for seg, ph in zip(comp.script.segments, comp.phases, strict=True) if ph == "tow"]
    assert len(tows) == len(turned[0][1].via) + 1      # to each turn, then along the lane
    for seg, v in zip(tows, turned[0][1].via, strict=False):
        assert math.dist((seg.x, seg.y), v) < 1e-3
    end = (tows[-1].x, tows[-1].y)
    lane = turned[0][1]
    assert math.dist(end, (lane.point[0] + LAG * math.cos(lane.heading), lane.point[1] + LAG * math.sin(lane.heading))) < 1e-3


def test_the_step_compiler_tows_a_third_object_past_two_delivered_ones() -> None:
    # g1 at the origin already holds o1 and o2 (delivered by an earlier step); r1 brings o3 from the west
    objects = {"o1": (0.0, 0.18), "o2": (0.0, -0.18), "o3": (-1.2, 0.0)}
    ctx = A.StepContext(objects, (2.5, 2.5), {"r1": 1.0}, goal_radius={"g1": 0.30})
    act = SimpleNamespace(robots=("r1",), op="transfer", from_site="o3", to_site="g1", objects=("o3",),
                          path=[(-1.2, 0.0), (0.0, 0.0)])
    ids = iter(range(1, 99))
    start = (-2.0, 0.0, 0.0)
    (ca,) = A.compile_step([act], {"r1": start}, {"r1": 1}, lambda: next(ids), ctx, geo=GEO)
    comp = ca.scripts["r1"]
    path = _car_path(comp, start)
    # the straight tow along y = 0 would have driven between them at 0.18 m (and shoved both); the car
    # keeps 0.2 m off both
    assert _gap(path, [objects["o1"], objects["o2"]]) >= R.DELIVERY_CLEAR - 0.02

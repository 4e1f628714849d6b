"""Multi-object (MOCCT) plans in the HIL: a single-car TRANSFER (hook, tow, unhook) end to end, and the
step compiler / re-planner the MultiObjectExecutive relies on."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from groundstation import geometry as G
from groundstation.executive_multi import formula_holds, replan_from
from groundstation.fleet import scripts as FS
from groundstation.fleet.actions import StepContext, compile_step
from groundstation.fleet.dispatch import ScriptIds
from groundstation.fleet.records import read_events
from groundstation.mocct import docking as D
from groundstation.mocct import plan_multi
from groundstation.mocct import recipes as R
from groundstation.planning import dubins
from groundstation.planning import validity as V
from groundstation.scenario import load_scenario, parse_scenario
from protocol import script as S

ONE = """
schema = 1
name = "multi-one-transfer"
seed = 1
[arena]
size = [5.0, 5.0]
[[robots]]
id = "r1"
pose = [-0.5, 2.0, 0.0]
tail = { length = 1.00, mass = 0.050 }
tag = { id = 20, size = 0.10, height = 0.12 }
[[objects]]
id = "o1"
pose = [-1.6, 1.5, 0.0]
shape = "cylinder"
size = 0.075
mass = 0.030
labels = ["PINK"]
tag = { id = 40, size = 0.10, height = 0.05 }
[[goals]]
id = "g1"
position = [0.0, 0.0]
radius = 0.30
[task]
kind = "multi"
formula = "forall o. PINK(o) -> AT(o, g1)"
capacity = { single = 1, pair = 5 }
mode = "both"
"""


FIVE = """
schema = 1
name = "multi-pair-five"
seed = 1
[arena]
size = [5.0, 5.0]
[[robots]]
id = "r1"
pose = [-0.6, 1.3, 2.5]
tail = { length = 1.00, mass = 0.050 }
tag = { id = 20, size = 0.10, height = 0.12 }
[[robots]]
id = "r2"
pose = [0.1, -1.6, -2.3]
tail = { length = 1.00, mass = 0.050 }
tag = { id = 21, size = 0.10, height = 0.12 }
[[objects]]
id = "o1"
pose = [-0.2, 0.6, 0.0]
shape = "cylinder"
size = 0.075
mass = 0.030
labels = ["PINK"]
tag = { id = 40, size = 0.10, height = 0.05 }
[[objects]]
id = "o2"
pose = [0.2, 0.6, 0.0]
shape = "cylinder"
size = 0.075
mass = 0.030
labels = ["PINK"]
tag = { id = 41, size = 0.10, height = 0.05 }
[[objects]]
id = "o3"
pose = [0.0, 0.25, 0.0]
shape = "cylinder"
size = 0.075
mass = 0.030
labels = ["PINK"]
tag = { id = 42, size = 0.10, height = 0.05 }
[[objects]]
id = "o4"
pose = [-0.2, -0.1, 0.0]
shape = "cylinder"
size = 0.075
mass = 0.030
labels = ["PINK"]
tag = { id = 43, size = 0.10, height = 0.05 }
[[objects]]
id = "o5"
pose = [0.2, -0.1, 0.0]
shape = "cylinder"
size = 0.075
mass = 0.030
labels = ["PINK"]
tag = { id = 44, size = 0.10, height = 0.05 }
[[goals]]
id = "g1"
position = [-1.5, 0.0]
radius = 0.30
[task]
kind = "multi"
formula = "forall o. PINK(o) -> AT(o, g1)"
capacity = { single = 1, pair = 5 }
mode = "both"
"""


def test_docked_pair_sweeps_a_five_object_cluster_into_the_goal_in_the_hil(tmp_path):
    """MOCCT plans dock + pair transfer (C1 = 1, C2 = 5); the pair docks in free space, drives abreast
    to the cluster, scoops it with the joined chain and tows it into the goal."""
    from hil.simrun import SimOptions, run_scenario

    sc = parse_scenario(FIVE)
    plan = plan_multi(sc)
    assert [a.op for a in plan.steps[0]] == ["transit", "transit", "dock", "transfer"]
    res = run_scenario(sc, SimOptions(out=str(tmp_path / "run"), camera=False, max_time=200.0, progress=False))
    assert res["success"], (res["reason"], res["goal_errors"])
    assert all(e < 0.3 for e in res["goal_errors"].values())
    assert res["replans"] == 0 and res["failures"] == 0
    runs = [e for e in read_events(tmp_path / "run" / "events.jsonl") if e.get("kind") == "script_done"]
    assert {e["label"] for e in runs} >= {"dock", "transfer"}


def test_paper_fig4_6_seven_objects_two_solo_hooks_then_a_docked_pair_in_the_hil(tmp_path):
    """The dissertation's seven-object run (Figures 4.6-4.11): two solo transfers into the central goal,
    then the pair docks and sweeps the five-object cluster in without knocking the delivered two out
    (its drive to the cluster keeps off them, it turns for the goal without looping)."""
    from hil.simrun import SimOptions, run_scenario

    sc = load_scenario("paper_fig4_6")
    res = run_scenario(sc, SimOptions(out=str(tmp_path / "run"), camera=False, max_time=200.0, progress=False))
    assert res["success"], (res["reason"], res["goal_errors"])
    assert res["satisfied"] and res["replans"] == 0 and res["failures"] == 0
    assert all(e < 0.3 for e in res["goal_errors"].values()), res["goal_errors"]
    events = read_events(tmp_path / "run" / "events.jsonl")
    docks = [e for e in events if e.get("kind") == "script_done" and e.get("label") == "dock"]
    assert len(docks) == 2                          # anchor and follower of one dock
    assert res["sim_time_s"] < 200.0


def test_paper_f2_two_solo_hooks_then_a_pair_sweep_off_the_top_wall_in_the_hil(tmp_path):
    """Scenario 2 (eq 4.11, Figure 4.12(a)): F2 holds after one dock; the pair's cluster lies near the
    top wall, so the sweep turns away from it and its drive stays inside the cars' fence."""
    from hil.simrun import SimOptions, run_scenario

    sc = load_scenario("paper_f2")
    res = run_scenario(sc, SimOptions(out=str(tmp_path / "run"), camera=False, max_time=200.0, progress=False))
    assert res["success"] and res["satisfied"], (res["reason"], res["goal_errors"])
    assert res["replans"] == 0 and res["failures"] == 0
    at_goal = {o for o, e in res["goal_errors"].items() if e <= 0.3}
    assert len(at_goal) == 4 and len(at_goal & {"o1", "o2", "o4"}) >= 2, res["goal_errors"]
    events = read_events(tmp_path / "run" / "events.jsonl")
    assert not [e for e in events if e.get("kind") == "fault"]          # no geofence stop
    assert len([e for e in events if e.get("kind") == "script_done" and e.get("label") == "dock"]) == 2


@pytest.mark.slow
def test_paper_f3_four_cars_from_the_depot_deliver_f3_in_the_hil(tmp_path):
    """The dissertation's scenario 3 (Figure 4.13): four cars parked in the depot at g1, ten objects, three
    goals. F3 holds without a re-plan: the cars leave the depot in turns where their paths would meet
    (fleet/traffic.py), each single hook buckles (0.70 m tails, calibration/README.md "Tow per tail
    length"), and later deliveries into g1 and g3 tow in beside the objects already there. About 110 s
    simulated (3 min wall on two busy cores, hence slow)."""
    from hil.simrun import SimOptions, run_scenario

    sc = load_scenario("paper_f3")
    res = run_scenario(sc, SimOptions(out=str(tmp_path / "run"), camera=False, max_time=240.0, progress=False))
    assert res["success"] and res["satisfied"], (res["reason"], res["goal_errors"])
    assert res["replans"] == 0 and res["failures"] == 0
    events = read_events(tmp_path / "run" / "events.jsonl")
    assert not [e for e in events if e.get("kind") == "fault"]
    # the four cars never came within a car length of each other (their bodies would have collided)
    cars = [r.id for r in sc.robots]
    closest = min(math.dist(e["entities"][a][:2], e["entities"][b][:2]) for e in events if e.get("kind") == "poses"
                  for i, a in enumerate(cars) for b in cars[i + 1:])
    assert closest > 0.2, closest


@pytest.mark.slow
def test_paper_f2b_pair_brings_o1_o5_then_o2_o3_in_the_hil(tmp_path):
    """Scenario 2, second case (Figure 4.12(b)-(d)): the docked pair sweeps the corner cluster o1 + o5 in
    (its preferred heading ran the cars into the west wall, so another heading with a short run-in is
    taken), splits off the delivered cluster, docks again and brings o2 + o3. About 135 s simulated."""
    from hil.simrun import SimOptions, run_scenario

    sc = load_scenario("paper_f2b")
    res = run_scenario(sc, SimOptions(out=str(tmp_path / "run"), camera=False, max_time=240.0, progress=False))
    assert res["success"] and res["satisfied"], (res["reason"], res["goal_errors"])
    assert res["replans"] == 0 and res["failures"] == 0
    assert {o for o, e in res["goal_errors"].items() if e <= 0.3} == {"o1", "o2", "o3", "o5"}
    events = read_events(tmp_path / "run" / "events.jsonl")
    done = [e.get("label") for e in events if e.get("kind") == "script_done"]
    assert done.count("dock") == 4 and done.count("split") == 2      # two docks (two cars each), one split


def test_one_car_transfer_moves_the_object_into_the_goal_in_the_hil(tmp_path):
    from hil.simrun import SimOptions, run_scenario

    sc = parse_scenario(ONE)
    res = run_scenario(sc, SimOptions(out=str(tmp_path / "run"), camera=False, max_time=120.0, progress=False))
    assert res["success"], res["reason"]
    assert res["satisfied"] and res["goal_errors"]["o1"] < 0.3
    assert res["failures"] == 0 and res["replans"] == 0
    assert res["sim_time_s"] < 90.0


def _ctx(sc, poses):
    return StepContext({o.id: poses[o.id][:2] for o in sc.objects}, (sc.arena.size[0] / 2, sc.arena.size[1] / 2),
                       {r.id: r.tail.length for r in sc.robots})


def test_step_compiler_merges_transits_and_keeps_inside_the_fence():
    sc = load_scenario("paper_fig4_6")
    plan = plan_multi(sc)
    poses = {**{r.id: r.pose for r in sc.robots}, **{o.id: o.pose for o in sc.objects}}
    out = compile_step(plan.steps[0], {r.id: r.pose for r in sc.robots}, {"r1": 1, "r2": 2}, ScriptIds(7),
                       _ctx(sc, poses), geo=R.TowGeometry(wind_radius=0.25))
    # each car's transit is merged into its transfer; two deliveries into one goal take turns: both
    # hook (wave 0), then one tows in (wave 1), then the other (wave 2), on either side of the centre
    assert [(ca.op, ca.wave) for ca in out] == [("transfer", 0), ("transfer", 1), ("transfer", 0), ("transfer", 2)]
    for ca in out:
        (car, comp), = ca.scripts.items()
        start = poses[car] if ca.wave == 0 else next(c for c in out if c.wave == 0 and car in c.scripts
                                                     ).scripts[car].poses[-1]
        pts = FS.trace(start, comp.script)
        assert all(abs(x) < 2.05 and abs(y) < 2.05 for x, y, _ in pts), car     # FENCE_Y is 2.135 m
        kinds = [s.kind for s in comp.script.segments]
        if ca.wave == 0:
            wind = comp.script.segments[-1]
            assert wind.kind == S.WIND and wind.end == FS.END_HOOKED
            assert any(math.dist(o.pose[:2], (wind.x, wind.y)) < 1e-6 for o in sc.objects if o.id in ("o1", "o2"))
        else:
            assert kinds[0] == S.LINE and kinds.count(S.HOOK) == 1 and kinds[-1] == S.LINE
    tows = [ca.scripts[next(iter(ca.scripts))].script.segments[0] for ca in out if ca.wave > 0]
    assert math.dist((tows[0].x, tows[0].y), (tows[1].x, tows[1].y)) > 0.2          # separate delivery lines


def test_pair_step_docks_before_it_sweeps():
    sc = load_scenario("paper_f2")
    plan = plan_multi(sc)
    step = plan.steps[1]
    poses = {"r1": (0.2, 0.3, 0.0), "r2": (-0.3, -0.2, 0.0), **{o.id: o.pose for o in sc.objects}}
    out = compile_step(step, {"r1": poses["r1"], "r2": poses["r2"]}, {"r1": 1, "r2": 2}, ScriptIds(50),
                       _ctx(sc, poses))
    ops = [ca.op for ca in out]
    # the anchor drives in first; the follower's approach and its run along the anchor's tail form one
    # group with the anchor's wait, so the follower only sets off once the anchor is in place
    assert ops == ["transit", "dock", "transfer"]
    assert set(out[0].scripts) == {"r1"}
    dock = out[1]
    assert dock.group is not None and set(dock.scripts) == {"r1", "r2"}
    anchor, foll = dock.scripts["r1"].script, dock.scripts["r2"].script
    assert [s.kind for s in anchor.segments] == [S.HOLD] and anchor.segments[0].end == FS.END_DOCKED
    assert foll.segments[-1].end == FS.END_DOCKED
    assert anchor.segments[0].timeout > sum(s.timeout for s in foll.segments)     # waits out the follower
    # the docking spot keeps off every object, inside the fence
    sw_pts = FS.sample_script(poses["r1"], out[0].scripts["r1"].script)
    assert all(abs(x) < 2.1 and abs(y) < 2.1 for x, y, _ in sw_pts)
    pair = out[2]
    assert pair.group is not None and all(len(c.script.segments) >= 3 for c in pair.scripts.values())
    for ca in out:
        for comp in ca.scripts.values():
            assert S.from_mission_items(S.to_mission_items(comp.script)) == comp.script


def test_dock_spot_and_tail_prediction():
    geo = R.TowGeometry(tail_length=0.7)
    objs = ((0.0, 0.0), (0.3, 0.2))
    a = D.choose_dock(((-1.5, -1.0, 0.0), (1.5, -1.0, 0.0)), (1.0, 1.0, 0.0), objs, (2.5, 2.5), 0.7, geo)
    fp = D.dock_footprint(a, 0.7, geo)
    d = min(math.dist(p, o) for p in fp for o in objs)
    assert d >= geo.dock_keep and abs(fp).max() <= 2.5 - geo.wall_margin + 1e-9
    # a straight drive leaves the tail straight behind; after a quarter turn its end cuts the corner
    straight = D.predict_tail_end(np.array([(x, 0.0, 0.0) for x in np.linspace(0, 2, 100)]), 0.7)
    assert math.dist(straight, (2.0 - 0.11 - 0.7, 0.0)) < 1e-6
    turn = [(0.3 * math.sin(t), 0.3 - 0.3 * math.cos(t), t) for t in np.linspace(0, math.pi / 2, 50)]
    bent = D.predict_tail_end(np.array(turn + [(0.3, 0.3 + y, math.pi / 2) for y in np.linspace(0, 0.3, 20)]), 0.7)
    # a straight tail would end at (0.3, -0.21); the dragged end cut the corner, towards where the car came from
    assert bent[0] < 0.0 and bent[1] > -0.21 + 0.1
    assert math.dist(bent, (0.3, 0.6 - 0.11)) <= 0.7 + 1e-9


def test_pair_route_near_a_wall_and_past_delivered_objects():
    """The compile-time fixes behind paper_fig4_6 / paper_f2: a cluster near the top wall is swept
    on a heading turned off the goal line, with a loaded turn that keeps the outer car inside the
    fence (no full loop); the dock's predicted follower pose faces the way it really docks; the dock
    spot keeps the docked pair's drive off objects already delivered."""
    geo = R.TowGeometry(tail_length=0.7, wind_radius=0.25)
    cluster = [(0.9, 1.1), (1.3, 1.4)]
    (out, sw), *_ = D.sweep_candidates(cluster, (0.0, 0.0), 0.7, 0.075, geo, (2.5, 2.5), True)
    assert sw.free_turn and out < 0.2
    fence = V.Clearance((2.5, 2.5), margin=geo.wall_margin)
    lead = D.goal_lead(sw, geo, fence)
    pm = ((sw.past[0][0] + sw.past[1][0]) / 2, (sw.past[0][1] + sw.past[1][1]) / 2, sw.heading)
    turn = sum(abs(p.sweep) for p in dubins.pieces(pm, lead, geo.formation_radius) if p.kind == "ARC")
    assert turn < 1.5 * math.pi                        # one turn for the goal, never a loop
    # the straight run from the lead passes through the goal
    d = abs(-math.sin(lead[2]) * (0.0 - lead[0]) + math.cos(lead[2]) * (0.0 - lead[1]))
    assert d < 1e-6 and math.dist(lead[:2], (0.0, 0.0)) <= geo.goal_run + 1e-9
    pt = D.pair_transfer(((0.3, 1.2, sw.heading), (0.6, 1.0, sw.heading)), sw, (1, 2), geo=geo, clear=fence)
    assert not [s for c in pt.values() for s in c.script.segments if s.kind == S.ARC and abs(s.arg) > 1.5 * math.pi]
    # the follower's predicted end pose: facing the anchor's (virtual) heading, not the sweep's
    a = (-1.0, 0.5, 2.0)
    sw2 = D.with_tail(replace(sw, anchor=a), a, 0.7, geo)
    dk = D.dock_run(sw2, (3, 4), geo=geo)
    assert abs(G.wrap(dk["follower"].poses[-1][2] - a[2])) < 1e-9
    # a delivered object at the goal: the dock is chosen so the pair's drive to the entry keeps off it
    delivered = ((0.0, 0.0),)
    cars = ((-1.1, 0.6, 2.5), (1.1, 0.05, -0.5))
    anchor = D.choose_dock(cars, sw.entry, tuple(cluster) + delivered, (2.5, 2.5), 0.7, geo, delivered)
    half = (2 * geo.lock_radius - geo.dock_side) / 2
    q = (anchor[0] + half * math.sin(anchor[2]), anchor[1] - half * math.cos(anchor[2]), anchor[2])
    path = dubins.sample_poses(dubins.shortest(np.array([q]), np.array([sw.entry]), geo.formation_radius), 64)[0]
    assert np.hypot(path[:, 0], path[:, 1]).min() > 0.35


def test_replan_from_tracked_world_counts_delivered_objects():
    sc = load_scenario("paper_f2")
    plan = plan_multi(sc)
    moved = {**{o.id: o.pose for o in sc.objects}, **{r.id: r.pose for r in sc.robots}}
    moved["o1"] = (0.05, -0.05, 0.0)          # o1 already delivered, o4 pushed somewhere else
    moved["o4"] = (1.0, -1.2, 0.0)
    new = replan_from(sc, moved, plan)
    assert new.satisfied and new.steps
    assert math.dist(new.sites["o1"], (0.05, -0.05)) < 1e-6 and math.dist(new.sites["o4"], (1.0, -1.2)) < 1e-6
    assert not formula_holds(sc, moved)                 # 1 of 4 at g1: the new plan still has work to do
    with pytest.raises(Exception, match="formula|reach|plan"):
        bad = parse_scenario(ONE.replace('formula = "forall o. PINK(o) -> AT(o, g1)"', 'formula = "NUM(g1) = 3"'))
        replan_from(bad, {}, plan)


def test_a_pair_that_delivered_splits_and_docks_again_before_it_moves_on():
    """paper_f2b: the pair brings o1 + o5, then (still docked in the plan) o2 + o3. Driving on docked would
    tow the delivered cluster out of g1 in the chain's V, so the executive splits the pair and docks it
    again where the next sweep starts; a pair that did not just deliver is left as planned."""
    from groundstation.executive_multi import redock_after_delivery

    plan = plan_multi(load_scenario("paper_f2b"))
    assert [a.op for a in plan.steps[1]] == ["transit", "transfer"] and len(plan.steps[1][0].robots) == 2
    out = redock_after_delivery(plan.steps[1], plan.steps[0], [("r1", "r2")])
    assert [a.op for a in out] == ["split", "dock", "transfer"]
    assert out[1].to_site == plan.steps[1][0].to_site and set(out[1].robots) == {"r1", "r2"}
    assert redock_after_delivery(plan.steps[1], plan.steps[0], []) == list(plan.steps[1])   # not docked
    assert redock_after_delivery(plan.steps[0], [], [("r1", "r2")]) == list(plan.steps[0])  # nothing delivered

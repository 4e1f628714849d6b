"""SPLIT end to end in the HIL (paper_split): a docked pair tows a cluster into g1, parts (one car holds,
the other reverses until the hall sensors read undocked), then each car hooks and tows a single object
to its own goal. Plus the split compiler / coordination the MultiObjectExecutive relies on."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest

from groundstation.cli import main
from groundstation.executive_multi import missing_splits, split_groups
from groundstation.fleet import scripts as FS
from groundstation.fleet.actions import StepContext
from groundstation.fleet.dispatch import ScriptIds
from groundstation.fleet.records import read_events
from groundstation.mocct import plan_multi
from groundstation.mocct import recipes as R
from groundstation.mocct.model import build_problem
from groundstation.mocct.plan import Action
from groundstation.planning import validity as V
from groundstation.scenario import load_scenario
from protocol import script as S
from tests.mocct.checker import at, replay


def _ctx(sc, objects):
    return StepContext(dict(objects), (sc.arena.size[0] / 2, sc.arena.size[1] / 2),
                       {r.id: r.tail.length for r in sc.robots})


def test_paper_split_plan_docks_tows_as_a_pair_then_splits():
    plan = plan_multi("paper_split")
    assert plan.satisfied and plan.optimal
    one, two = ([a.op for a in st] for st in plan.steps)
    assert one == ["transit", "transit", "dock", "transfer"]
    assert two.count("split") == 2 and two.count("transfer") == 2          # one split action per leaving car
    pair = plan.steps[0][-1]
    assert set(pair.objects) == {"o1", "o2", "o3"} and pair.to_site == "g1"
    solo = {a.robots[0]: a.to_site for a in plan.steps[1] if a.op == "transfer"}
    assert sorted(solo.values()) == ["g2", "g3"] and len(solo) == 2
    # an independent replay: docked before the pair transfer, split only a docked pair, costs add up
    sc = load_scenario("paper_split")
    P = build_problem(sc, plan.mode)
    where = replay(plan, sc, P.dock_cost, P.split_cost)
    assert at(where, "g1") == {"o1", "o2", "o3"} and at(where, "g2") == {"o4"} and at(where, "g3") == {"o5"}


def test_plan_multi_cli_json_shows_the_split(capsys):
    assert main(["plan", "multi", "paper_split", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["satisfied"] and [a["op"] for a in doc["steps"][1]].count("split") == 2
    assert {tuple(sorted(a["robots"])) for a in doc["steps"][1] if a["op"] == "split"} == {("r1", "r2")}


def test_split_step_compiles_to_one_group_hold_and_reverse():
    sc = load_scenario("paper_split")
    plan = plan_multi(sc)
    # where the pair stands after the pair transfer in the HIL (seed 1), the cluster in the V behind it
    cars = {"r1": (-1.30, 0.13, 2.27), "r2": (-0.84, 0.51, 2.27)}
    objects = {"o1": (-0.57, 0.02), "o2": (-0.70, -0.06), "o3": (-0.82, -0.14), "o4": (-1.1, 1.0), "o5": (-1.1, -1.0)}
    geo = R.TowGeometry()
    out = split_groups(plan.steps[1], cars, _ctx(sc, objects), ScriptIds(30), FS.CarLimits(), geo, label="s2")
    assert len(out) == 1                                # both planner split actions: one physical split
    (ca,) = out
    assert ca.op == "split" and ca.group is not None and set(ca.scripts) == {"r1", "r2"}
    kinds = {c: [s.kind for s in comp.script.segments] for c, comp in ca.scripts.items()}
    hold = next(c for c, k in kinds.items() if k == [S.SPLIT])
    drive = "r1" if hold == "r2" else "r2"
    h, d = ca.scripts[hold].script, ca.scripts[drive].script
    assert h.segments[0].end == FS.END_UNDOCKED and h.segments[0].arg == 0.0 and h.segments[0].speed == 0.0
    assert [s.kind for s in d.segments] == [S.SPLIT, S.SPLIT]
    assert [s.end for s in d.segments] == [FS.END_UNDOCKED, FS.END_DISTANCE]
    assert all(s.speed < 0 and s.arg == 1.0 for s in d.segments)           # role 1 (drive), reversing
    assert d.segments[0].z == pytest.approx(geo.split_reach) and d.segments[1].z == pytest.approx(geo.split_after)
    assert h.segments[0].timeout > d.segments[0].timeout                    # the hold outwaits the reverse
    assert h.script_id != d.script_id
    for s in (h, d):
        assert S.from_mission_items(S.to_mission_items(s)) == s
    # the reversing car's line keeps off the cluster (here r1: r2 would reverse through o1-o3)
    assert drive == "r1"


def test_split_pick_reverses_the_car_whose_line_is_clear():
    geo = R.TowGeometry()
    a, b = (0.0, 0.3, 0.0), (0.0, -0.3, 0.0)            # abreast, facing +x
    fence = V.Clearance((2.5, 2.5), margin=0.45)
    behind_a = ((-0.8, 0.3),)
    behind_b = ((-0.8, -0.3),)
    assert R.split_pick((a, b), behind_a, fence, geo) == 1
    assert R.split_pick((a, b), behind_b, fence, geo) == 0
    # near the left wall: the car whose reverse would leave the fence holds
    wall_a, wall_b = (-1.0, 0.3, 0.0), (-1.0, -0.3, math.pi)
    assert R.split_pick((wall_a, wall_b), (), fence, geo) == 1
    end = R.split_reach_end(a, geo)
    assert math.dist(end[:2], (-(geo.split_reach + geo.split_after), 0.3)) < 1e-9


def test_paper_split_runs_end_to_end_in_the_hil(tmp_path):
    """The pair docks (hall docked on both cars), tows the cluster into g1, splits (hall free on both)
    and each car then hooks its own object and tows it to its goal; no script runs twice."""
    from hil.simrun import SimOptions, run_scenario

    sc = load_scenario("paper_split")
    res = run_scenario(sc, SimOptions(out=str(tmp_path / "run"), camera=False, seed=1, max_time=200.0,
                                      progress=False))
    assert res["success"] and res["satisfied"], (res["reason"], res["goal_errors"])
    assert res["replans"] == 0 and res["failures"] == 0
    assert all(e <= 0.3 for e in res["goal_errors"].values()), res["goal_errors"]
    assert res["duplicate_runs"] == []
    assert all(n == 1 for runs in res["exec_runs"].values() for n in runs.values())
    ev = read_events(tmp_path / "run" / "events.jsonl")
    hall = [(e["t"], e["car"], e["state"]) for e in ev if e.get("kind") == "hall"]
    splits = [e for e in ev if e.get("kind") == "dispatch" and e.get("label") == "split"]
    assert {e["car"] for e in splits} == {"r1", "r2"} and len(splits) == 2
    t_split = min(e["t"] for e in splits)
    (done,) = [e for e in ev if e.get("kind") == "split_done"]
    for car in ("r1", "r2"):
        docked = [t for t, c, s in hall if c == car and s == "docked"]
        assert docked and docked[0] < t_split                    # docked before the split ...
        freed = [t for t, c, s in hall if c == car and s == "free" and t > t_split]
        assert freed and freed[0] <= done["t"]                   # ... free when it is done
        assert not [t for t, c, s in hall if c == car and s == "docked" and t > freed[0]]   # no re-join
        solo = [e for e in ev if e.get("kind") == "script_done" and e.get("car") == car
                and e.get("label") == "transfer" and e["t"] > done["t"]]
        assert len(solo) == 1                                    # each car goes on alone ...
        assert [t for t, c, s in hall if c == car and s == "hooked" and t > done["t"]]   # ... hooking its object
    assert res["goal_errors"]["o4"] <= 0.3 and res["goal_errors"]["o5"] <= 0.3


def test_a_step_that_uses_a_still_docked_car_alone_gets_a_split_first():
    """A re-plan from the tracked world knows no docked pairs: its solo actions for cars whose hall sensors
    still read docked are preceded by a split; a step that moves the pair together, or splits it, is not."""
    def act(robots, op):
        return Action(tuple(robots), op, "a", "b", (), [(0.0, 0.0), (1.0, 0.0)])

    solo = [act(["r1"], "transit"), act(["r1"], "transfer"), act(["r2"], "transfer")]
    (sp,) = missing_splits(solo, [("r1", "r2")])
    assert sp.op == "split" and set(sp.robots) == {"r1", "r2"}
    assert missing_splits(solo, []) == []
    assert missing_splits([act(["r1", "r2"], "transfer")], [("r1", "r2")]) == []
    assert missing_splits([act(["r1", "r2"], "split"), *solo], [("r1", "r2")]) == []
    assert len(missing_splits([act(["r1", "r2"], "dock")], [("r1", "r2")])) == 1      # docking again
    assert missing_splits([act(["r3"], "transfer")], [("r1", "r2")]) == []
    # the inserted split compiles like a planned one
    sc = load_scenario("paper_split")
    cars = {"r1": (0.0, 0.3, 0.0), "r2": (0.0, -0.3, 0.0)}
    out = split_groups(missing_splits(solo, [("r1", "r2")]), cars, _ctx(sc, {}), ScriptIds(5), FS.CarLimits(),
                       R.TowGeometry())
    assert len(out) == 1 and set(out[0].scripts) == {"r1", "r2"}


def test_firmware_split_segments_reverse_and_report_the_wait():
    """The firmware's own SPLIT segment (executor.py, in-process on the physics world): role 1 at a negative
    speed reverses along the heading by z; role 0 holds still and reports its wait as progress (else the
    ground station's monitor calls it stalled after 5 s)."""
    from hil.inproc import InProcessCar
    from hil.world import World

    sc = load_scenario("paper_split")
    # r1 in the open (at its start its straight tail ends at the wall, and a car cannot push its chain
    # through a wall)
    sc = replace(sc, robots=(replace(sc.robots[0], pose=(0.0, 1.5, 0.3)), sc.robots[1]))
    w = World.from_scenario(sc, 1)
    x0, y0, th = w.poses()["r1"]
    car = InProcessCar(w, "r1")
    res = car.run(S.Script(70, [S.Segment(S.SPLIT, -0.3, FS.END_DISTANCE, 10.0, 1.0, z=0.4)], role=2))
    assert res.state == "done"
    x1, y1, _ = w.poses()["r1"]
    along = (x1 - x0) * math.cos(th) + (y1 - y0) * math.sin(th)
    assert along == pytest.approx(-0.4, abs=0.06) and abs(-(x1 - x0) * math.sin(th) + (y1 - y0) * math.cos(th)) < 0.05
    ex = car.ex
    assert ex.load(S.Script(71, [S.Segment(S.SPLIT, 0.0, FS.END_DOCKED, 4.0, 0.0)], role=1)) is None
    ok, _, why = ex.start(71, car.now)
    assert ok, why
    p = w.poses()["r1"]
    for _ in range(200):                               # 2 s of a 4 s wait
        car.tick()
    assert ex.progress == pytest.approx(0.5, abs=0.02) and ex.cmd_speed == 0.0
    assert math.dist(w.poses()["r1"][:2], p[:2]) < 0.01 and ex.state == car.fw["executor"].RUNNING

"""Compilation: u- Dubins segments end at the primitive's start pose; MOCCT actions give valid scripts."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from groundstation.fleet import scripts as FS
from groundstation.mocct import docking as D
from groundstation.mocct import recipes as R
from protocol import script as S


def ang(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


@pytest.mark.parametrize("seed", range(30))
def test_dubins_approach_ends_at_start_pose(seed):
    rng = random.Random(seed)
    robot = (rng.uniform(-2, 2), rng.uniform(-1.8, 1.8), rng.uniform(-math.pi, math.pi))
    start = (rng.uniform(-2, 2), rng.uniform(-1.8, 1.8), rng.uniform(-math.pi, math.pi))
    motion = FS.PrimitiveMotion("U1", start, (FS.Move("line", speed=0.4, length=0.5, end=FS.END_OBJECT_STOPPED,
                                                    end_arg=0.3),), target=40)
    out = FS.compile_primitive(motion, robot, 7)
    n_pre = out.phases.count("u-")
    assert n_pre >= 1 and all(s.kind in (S.LINE, S.ARC) for s in out.script.segments[:n_pre])
    # integrate the segments alone (independent of the compiler's own bookkeeping)
    traced = FS.trace(robot, out.script)
    x, y, h = traced[n_pre - 1]
    assert math.hypot(x - start[0], y - start[1]) < 2e-3            # within 2 mm (1e-4 m wire grid)
    assert ang(h, start[2]) < 5e-3                                 # short LINEs on the 1e-4 m grid
    # the object-moving line then heads along the start heading for 0.5 m
    xe, ye, _ = traced[n_pre]
    assert abs(math.hypot(xe - x, ye - y) - 0.5) < 2e-3
    assert out.script.target == 40 and out.script.segments[n_pre].end == FS.END_OBJECT_STOPPED
    assert S.from_mission_items(S.to_mission_items(out.script)) == out.script   # wire round trip
    # u- length is a shortest path: never shorter than the straight distance
    assert out.approach_length >= math.hypot(start[0] - robot[0], start[1] - robot[1]) - 1e-9


def test_transfer_with_a_turned_entry_still_winds_round_to_face_the_goal():
    """The entry turns (u- keeps off an object) by k * 30 degrees; the winding sweeps that much more or less,
    so the tow starts facing the goal (issue 33: else the tow's LINE turned the car round into a wall)."""
    from groundstation.planning import validity as V

    bundle, goal = (1.95, -0.5), (1.6, -1.2)
    robot = (0.64, -0.69, 2.06)
    plain = R.transfer(robot, bundle, goal, 1)
    fenced = R.transfer(robot, bundle, goal, 2, clear=V.Clearance((2.5, 2.5), margin=0.45))
    for out in (plain, fenced):
        kinds = [s.kind for s in out.script.segments]
        traced = FS.trace(robot, out.script)
        at_tow = traced[kinds.index(S.WIND) - 1]      # where the planned winding (ARC) ends
        assert abs(math.remainder(at_tow[2] - R.heading_to(bundle, goal), 2 * math.pi)) < 0.05
    fk = [s.kind for s in fenced.script.segments]
    pk = [s.kind for s in plain.script.segments]
    assert fenced.script.segments[fk.index(S.WIND) - 1].arg != plain.script.segments[pk.index(S.WIND) - 1].arg


def test_arc_and_reverse_moves_propagate():
    lim = FS.CarLimits(turning_radius=0.3)
    seg, end = FS.propagate((0.0, 0.0, 0.0), FS.Move("arc", sweep=math.pi / 2, radius=0.3), lim)
    assert seg.kind == S.ARC and (seg.x, seg.y) == (0.0, 0.3)
    assert math.isclose(end[0], 0.3, abs_tol=1e-9) and math.isclose(end[1], 0.3, abs_tol=1e-9)
    seg, end = FS.propagate((1.0, 1.0, 0.0), FS.Move("line", speed=-0.3, length=0.25), lim)
    assert seg.speed < 0 and math.isclose(end[0], 0.75) and end[2] == 0.0
    with pytest.raises(ValueError, match="unknown move kind"):
        FS.propagate((0, 0, 0), FS.Move("teleport"), lim)


def test_transfer_hooks_tows_and_unhooks():
    # hil/README "Hook" recipe: straight lead-in, arm, circle 2 pi + 1 rad (ARC), on until buckled (WIND),
    # tow, disarm, reverse, half circle against the winding, drive off
    out = R.transfer((-1.5, 1.0, 0.0), (-0.5, 0.5), (1.0, -1.0), 11, target=40)
    kinds = [s.kind for s in out.script.segments]
    assert S.WIND in kinds and kinds.count(S.HOOK) == 2
    wind = out.script.segments[kinds.index(S.WIND)]
    assert (round(wind.x, 3), round(wind.y, 3)) == (-0.5, 0.5) and wind.end == FS.END_HOOKED and wind.arg > 0.0
    arc = out.script.segments[kinds.index(S.WIND) - 1]
    assert arc.kind == S.ARC and arc.end == FS.END_DISTANCE and (arc.x, arc.y) == (wind.x, wind.y)
    assert arc.arg >= 2 * math.pi + R.TowGeometry().hook_extra - math.pi / 6 - 1e-6
    release = out.script.segments[kinds.index(S.HOOK, kinds.index(S.WIND)) + 1:]
    assert [s.kind for s in release] == [S.LINE, S.ARC, S.LINE] and release[0].speed < 0
    assert release[1].arg < 0                       # against the (CCW) winding
    tow = out.script.segments[kinds.index(S.WIND) + 1]
    assert tow.kind == S.LINE and math.dist((tow.x, tow.y), (1.0, -1.0)) < 0.5
    # u- reaches the wind circle: the robot is wind_radius from the bundle when it starts winding
    traced = FS.trace((-1.5, 1.0, 0.0), out.script)
    i = kinds.index(S.WIND) - 3            # pose after the last u- segment (HOOK does not move)
    assert abs(math.dist(traced[i][:2], (-0.5, 0.5)) - 0.20) < 2e-3
    assert S.from_mission_items(S.to_mission_items(out.script)) == out.script


def test_dock_pair_split_are_coordinated():
    d = D.dock((0.0, 0.0, 0.0), (1.0, 1.0, math.pi), ids=(21, 22))
    a, f = d["anchor"].script, d["follower"].script
    assert a.role == FS.ROLE_ANCHOR and f.role == FS.ROLE_FOLLOWER
    # the anchor waits (HOLD until docked) longer than the follower's whole drive; the follower ends with
    # the docked pair's run: LINE along the anchor's tail, ARC round its end, LINE back until DOCKED
    assert [s.kind for s in a.segments] == [S.HOLD] and a.segments[0].end == FS.END_DOCKED
    assert a.segments[0].timeout > sum(s.timeout for s in f.segments)
    assert [s.kind for s in f.segments[-3:]] == [S.LINE, S.ARC, S.LINE] and f.segments[-1].end == FS.END_DOCKED
    start, run = D.dock_frame((0.0, 0.0, 0.0), R.TowGeometry().tail_length, R.TowGeometry())
    x, y, _ = FS.trace((1.0, 1.0, math.pi), f)[-4]
    assert math.dist((x, y), start[:2]) < 2e-3                   # u- and the lead-in reach the run's start
    p = D.pair_tow(((0.0, 0.2, 0.0), (0.0, -0.2, 0.0)), (1.5, 0.0), ids=(23, 24))
    assert p["leader"].script.role == FS.ROLE_LEADER and p["follower"].script.role == FS.ROLE_FOLLOWER
    for c, lat in ((p["leader"], 0.2), (p["follower"], -0.2)):    # abreast to the goal, each on its side
        x, y, h = FS.trace((0.0, lat, 0.0), c.script)[-1]
        assert math.dist((x, y), (1.5, lat)) < 2e-3 and ang(h, 0.0) < 5e-3
        assert math.dist((x, y), c.end_pose[:2]) < 2e-3
    s = R.split((0, 0, 0), (0.4, 0, 0), ids=(25, 26))
    assert [c.script.segments[0].arg for c in s.values()] == [0.0, 1.0]
    for c in list(d.values()) + list(p.values()) + list(s.values()):
        assert S.from_mission_items(S.to_mission_items(c.script)) == c.script


@pytest.mark.parametrize("kind", ["line", "arc", "strike", "wind", "unwind", "hold", "hook"])
@pytest.mark.parametrize("speed", [0.3, -0.3])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_compiled_end_pose_is_the_motion_models(kind, speed, sign):
    """propagate's predicted pose is where protocol.motion (the car's model) says the emitted segment ends."""
    from protocol import motion

    lim = FS.CarLimits(turning_radius=0.3)
    start = (0.4, -0.2, 0.7)
    m = FS.Move(kind, speed=speed, length=0.5 * sign, sweep=1.2 * sign, radius=0.25, turns=0.75 * sign)
    seg, end = FS.propagate(start, m, lim)
    want = motion.end_pose(seg, *start, lock_radius=0.25)
    assert math.dist(end[:2], want[:2]) < 2e-4 and ang(end[2], want[2]) < 5e-4      # the 1e-4 m wire grid
    if kind in ("arc", "strike", "wind", "unwind"):
        # the Move's circle is on the left for sweep > 0 and the car stays on it either way; reversing
        # turns the heading the other way (the executor counts the wire's arg as the heading change)
        travel = (1.2 if kind in ("arc", "strike") else 0.75 * 2 * math.pi) * sign * (1.0 if speed > 0 else -1.0)
        assert ang(end[2], start[2] + travel) < 1e-5
        centre = (start[0] - sign * 0.25 * math.sin(start[2]), start[1] + sign * 0.25 * math.cos(start[2]))
        assert abs(math.dist(end[:2], centre) - 0.25) < 2e-4
        if kind != "strike":
            assert math.dist((seg.x, seg.y), centre) < 1e-4


def test_no_compiled_action_contains_a_dock_or_pair_segment():
    """The car refuses DOCK/PAIR at upload: every action compiles to segments it runs."""
    from groundstation.fleet.actions import StepContext, compile_action, compile_step
    from groundstation.fleet.dispatch import ScriptIds
    from groundstation.mocct.plan import Action

    poses = {"r1": (-1.5, 1.0, 0.0), "r2": (-1.5, -1.0, 0.0)}
    ids = ScriptIds(700)
    acts = [Action(("r1",), "transit", "r1", "o1", (), [(-1.5, 1.0), (-1.0, 0.5)]),
            Action(("r1",), "transfer", "o1", "g1", ("o1",), [(-1.0, 0.5), (1.0, -1.0)]),
            Action(("r1", "r2"), "transit", "r1", "g2", (), [(0.0, 0.0), (1.0, 0.5)]),
            Action(("r1", "r2"), "dock", "o3", "o3", (), [(0.0, 0.0)]),
            Action(("r1", "r2"), "transfer", "o3", "g2", ("o3",), [(0.0, 0.0), (1.5, 0.5)]),
            Action(("r1", "r2"), "split", "g2", "g2", (), [(1.5, 0.5)])]
    ctx = StepContext({"o1": (-1.0, 0.5), "o3": (0.3, 0.0)}, (2.5, 2.5), {"r1": 0.7, "r2": 0.7})
    compiled = [compile_action(a, poses, {"r1": 1, "r2": 2}, ids) for a in acts]
    compiled += compile_step(acts[3:5], poses, {"r1": 1, "r2": 2}, ids, ctx)
    compiled += compile_step(acts[2:4], poses, {"r1": 1, "r2": 2}, ids, ctx)
    kinds = {s.kind for ca in compiled for c in ca.scripts.values() for s in c.script.segments}
    assert kinds and S.DOCK not in kinds and S.PAIR not in kinds, kinds
    assert S.LINE in kinds and S.HOLD in kinds


def test_transit_to_own_position_is_a_short_hold():
    out = R.transit((0.5, 0.5, 0.3), (0.5, 0.5), 30, heading=0.3)
    assert [s.kind for s in out.script.segments] == [S.HOLD]


def test_every_planner_primitive_compiles_and_u_minus_reaches_its_approach_pose():
    from groundstation.planning.models import load_model
    from groundstation.planning.motion import describe

    model = load_model("paper")
    robot = (-1.5, 1.0, 0.0)
    obj = (-0.6, 0.4, 0.0)
    for i, (name, prim) in enumerate(model.primitives.items()):
        param = prim.d_range[1] if prim.kind == "analytic" else 0.0
        rm = describe(prim, obj, -0.6, -1, param, model)
        out = FS.compile_robot_motion(rm, robot, 100 + i, FS.CarLimits(model.robot.turning_radius), target=40)
        assert S.from_mission_items(S.to_mission_items(out.script)) == out.script, name
        n_pre = sum(1 for p in out.phases if p == "u-") - sum(1 for s in rm.segments if s.phase == "u-")
        x, y, h = FS.trace(robot, out.script)[n_pre - 1]
        assert math.hypot(x - rm.approach_pose[0], y - rm.approach_pose[1]) < 2e-3, name
        assert ang(h, rm.approach_pose[2]) < 5e-3, name
        assert len(out.script.segments) == n_pre + len(rm.segments)


def test_mocct_plan_actions_compile_to_valid_scripts():
    from groundstation.fleet.actions import compile_action
    from groundstation.fleet.dispatch import ScriptIds
    from groundstation.mocct.plan import Action

    poses = {"r1": (-1.5, 1.0, 0.0), "r2": (-1.5, -1.0, 0.0)}
    ids = ScriptIds(500)
    acts = [Action(("r1",), "transit", "r1", "o1", (), [(-1.5, 1.0), (-1.0, 0.5)]),
            Action(("r1",), "transfer", "o1", "g1", ("o1", "o2"), [(-1.0, 0.5), (-0.8, 0.6), (-1.0, 0.5), (1.0, -1.0)]),
            Action(("r1", "r2"), "dock", "o3", "o3", (), [(0.0, 0.0)]),
            Action(("r1", "r2"), "transfer", "o3", "g2", ("o3",), [(0.0, 0.0), (1.5, 0.5)]),
            Action(("r1", "r2"), "split", "g2", "g2", (), [(1.5, 0.5)])]
    seen = set()
    for a in acts:
        out = compile_action(a, poses, {"r1": 1, "r2": 2}, ids, target_tags={"o1": 40, "o3": 42})
        assert set(out.scripts) == set(a.robots)
        assert (out.group is not None) == (len(a.robots) == 2)
        for c in out.scripts.values():
            assert c.script.script_id not in seen
            seen.add(c.script.script_id)
            assert S.from_mission_items(S.to_mission_items(c.script)) == c.script
    tr = compile_action(acts[1], poses, {"r1": 1}, ids, target_tags={"o1": 40}).scripts["r1"].script
    wind = next(s for s in tr.segments if s.kind == S.WIND)
    assert wind.z > 0.2 and tr.target == 40                      # the wind circle encloses both objects
    with pytest.raises(ValueError, match="no current pose"):
        compile_action(acts[0], {}, {}, ids)


@pytest.mark.parametrize("turn", [-1, 1])
def test_u_minus_ends_with_the_requested_final_turn(turn):
    from groundstation.planning import dubins
    from groundstation.planning.validity import Clearance, clear_path

    rng = np.random.default_rng(4)
    rho = 0.3
    honoured = 0
    for _ in range(200):
        a = (*rng.uniform(-1.5, 1.5, 2), rng.uniform(-math.pi, math.pi))
        b = (*rng.uniform(-1.5, 1.5, 2), rng.uniform(-math.pi, math.pi))
        free, _, free_len = clear_path(a, b, rho, Clearance())
        pieces, bad, length = clear_path(a, b, rho, Clearance(final_turn=turn))
        assert bad == 0.0 and length >= free_len - 1e-9
        assert length <= free_len + Clearance().final_turn_penalty + 1e-9
        arcs = [p for p in pieces if p.kind == "ARC" and p.length > 0.01]
        end = pieces[-1].end
        assert math.dist(end[:2], b[:2]) < 1e-6            # still a path to the same pose
        if arcs and math.copysign(1, arcs[-1].sweep) == turn:
            honoured += 1
        # a word with the requested last turn is used whenever one exists within the penalty
        words = dubins.all_words(np.asarray(a, float), np.asarray(b, float), rho)[:, 0, :]
        ok = [float(words[w].sum()) * rho for w in range(6) if np.all(np.isfinite(words[w]))
              and not Clearance(final_turn=turn).wrong_turn(dubins.WORD_TYPES[w], words[w], rho)]
        if ok and min(ok) < free_len + Clearance().final_turn_penalty - 1e-6:
            assert math.isclose(length, min(ok), abs_tol=1e-6)
    assert honoured >= 180


def test_u_minus_backs_away_first_instead_of_driving_through_the_object():
    """A car stopped 0.41 m from the object, facing it, with a block beside it (paper_obstacle, non-uniform
    floor): every Dubins word intrudes, and the least-bad one used to run straight through the object and
    push it 2 m. The compiled u- now reverses first and keeps the car body off the object."""
    from groundstation.fleet.scripts import CarLimits, compile_robot_motion, sample_script
    from groundstation.planning.motion import RobotMotion
    from groundstation.planning.validity import Clearance

    obj = (0.676, -0.4597)
    block = ((-0.25, -0.25), (0.25, -0.25), (0.25, 0.25), (-0.25, 0.25))
    clear = Clearance((2.59, 2.135), margin=0.2, avoid=((*obj, 0.3),), obstacles=(block,))
    car = (1.09, -0.43, -2.78)
    q = (-0.757, -1.474, 0.749)
    rm = RobotMotion("U2", "strike", approach_pose=q, start_pose=q, end_pose=q, segments=())
    comp = compile_robot_motion(rm, car, 1, CarLimits(turning_radius=0.3), clear=clear)
    first = comp.script.segments[0]
    assert first.kind == S.LINE and first.speed < 0                 # made room by reversing
    pts = sample_script(car, comp.script)
    assert np.hypot(pts[:, 0] - obj[0], pts[:, 1] - obj[1]).min() > clear.contact
    assert math.dist(pts[-1][:2], rm.approach_pose[:2]) < 0.01
    # with room to turn, nothing changes: no extra move
    far = compile_robot_motion(rm, (1.6, 0.6, 0.0), 1, CarLimits(turning_radius=0.3), clear=clear)
    assert far.script.segments[0].kind != S.LINE or far.script.segments[0].speed > 0


def test_a_wrong_final_turn_counts_as_intrusion_so_a_brushing_right_turn_wins():
    """tailbot sim seed 2, strike 2 (hil.json): the only clear word ended turning left, which lays the chain
    on the wrong side and throws the strike into its other mode (lateral 0 instead of 20 cm right); the
    right-turning RSR brushes the object's 0.3 m clearance disc (not the car-body contact zone). The
    wrong turn now costs `final_turn_intrusion`, so the right turn is driven."""
    from dataclasses import replace

    from groundstation.fleet.scripts import CarLimits, compile_robot_motion
    from groundstation.planning.motion import RobotMotion
    from groundstation.planning.validity import Clearance

    obj = (-0.6845, 0.4274)
    q = (-0.6862, -1.3281, 1.7029)
    rm = RobotMotion("U2", "strike", approach_pose=q, start_pose=q, end_pose=q, segments=())
    car = (-0.72, 0.96, -0.52)

    def last_arc(clear):
        comp = compile_robot_motion(rm, car, 1, CarLimits(turning_radius=0.3), clear=clear)
        return [s.arg for s in comp.script.segments if s.kind == S.ARC and abs(s.arg) > 0.03][-1]

    clear = Clearance((2.59, 2.135), margin=0.2, avoid=((*obj, 0.3),), final_turn=-1)
    assert last_arc(clear) < 0                                                  # right, as the strike wants
    assert last_arc(replace(clear, final_turn_intrusion=0.0)) > 0               # the old rule: clear but left


def test_a_second_delivery_tows_in_beside_the_objects_already_in_the_goal():
    """The tow drives through its delivery point and a lag beyond: aimed at the centre again it shoves the
    object an earlier step delivered there out of the goal (paper_f3, issue 33)."""
    goal, bundle = (1.6, -1.2), (2.1, -0.5)
    assert R.delivery_point(bundle, goal, (), 0.33) == goal
    there = ((1.6, -1.2),)
    p = R.delivery_point(bundle, goal, there, 0.33)
    assert 0.1 < math.dist(p, goal) <= 0.22 + 1e-9                      # still inside the 0.3 m goal
    h = R.heading_to(bundle, p)
    end = (p[0] + 0.33 * math.cos(h), p[1] + 0.33 * math.sin(h))
    assert R._seg_gap(there[0], bundle, end) >= 0.2
    th = R.heading_to(bundle, goal)
    # an object off to one side: the tow goes by on the other side, or straight in when already clear
    side = ((1.6 + 0.25 * math.sin(th), -1.2 - 0.25 * math.cos(th)),)
    assert R.delivery_point(bundle, goal, side, 0.33) == goal

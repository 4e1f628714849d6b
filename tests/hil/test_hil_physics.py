"""Physical sanity of the HIL world: friction, drag (U1), strike (U2), hook, magnets, pair towing.

The car motions here are the recipes the fleet compiles into motion-script segments (see
hil/README.md): U1 = tangent approach + one full circle at steering lock around the object +
straight pull; U2 = circle at lock at 1.5 m/s with the object 0.4 m outside the circle.
"""

from __future__ import annotations

import math

import pytest
from hil_recipes import Hold, arc_time, dist_time, run, scenario

from groundstation.errors import BadInput
from hil.params import PhysicsParams
from hil.world import HALL_DOCKED, HALL_FREE, HALL_HOOKED, World

IDEAL = {"profile": "ideal"}     # the exact, repeatable world (hil/params.py PROFILES) for open-loop checks


def one_object(robot_pose, shape="cylinder", physics=None):
    sc = scenario([("r1", robot_pose)], [("o1", (0.0, 0.0, 0.0), shape)], physics=physics)
    return World.from_scenario(sc, seed=1)


def u1(shape="cylinder"):
    """Drag U1 (φ = 0): approach on the tangent, wrap with one circle at lock, pull straight on."""
    w = one_object((-0.6, -0.23, 0.0), shape)
    R, v, lock = w.params.turn_radius, 0.4, w.params.max_steer
    assert abs(R - 0.23) < 0.01
    samples = []
    moves = [(v, 0.0, dist_time(0.6, v), 0), (v, lock, arc_time(w, 2 * math.pi, v), 0),
             (v, Hold(0.0), dist_time(1.5, v), 0)]
    run(w, {"r1": moves}, settle=0.0)
    samples.append(w.poses()["o1"])
    car_at_stop = w.poses()["r1"]
    run(w, {"r1": []}, settle=1.0)
    return w, samples[0], car_at_stop


def strike_radius(w, v):
    """The circle a car at steering lock drives at speed v: the lock radius, or wider where the tyres' grip
    (the drive joint's limit) cannot hold it, v²/R ≤ F/m (hil/world.py `_yaw_rate`)."""
    p = w.params
    grip = min(p.motor_force_max, p.mu_robot * 0.7 * p.g) / 0.7
    return max(p.turn_radius, v * v / grip)


def u2():
    """Strike U2: 1.5 rounds at steering lock, 1.5 m/s, the circle's centre 0.6 m from the object (the
    tail hits after the first round, Figure 3.7)."""
    v, reach = 1.5, 0.6
    w = one_object((0.0, 0.0, 0.0))
    R = strike_radius(w, v)
    assert 0.28 < R < 0.30                       # 1.5 m/s needs 7.8 m/s² at 0.29 m: μ_r g
    w = one_object((-(reach - R) - R - 0.5, -R, 0.0))
    moves = [(v, 0.0, dist_time(0.5, v), 0), (v, w.params.max_steer, 1.5 * 2 * math.pi * R / v, 0)]
    run(w, {"r1": moves}, settle=1.5)
    return w


def test_released_object_stops_within_a_few_cm_as_coulomb_friction_predicts():
    w = one_object((-1.5, 1.0, 0.0))
    b = w.objects["o1"]
    v0 = 0.5
    b.velocity = (v0, 0.0)
    for _ in range(100):
        w.step(0.01)
    x, y, _ = w.poses()["o1"]
    expected = v0 ** 2 / (2 * w.params.mu_object * w.params.g)     # 1.9 cm
    assert abs(x - expected) < 0.25 * expected
    assert abs(y) < 1e-6
    assert math.hypot(*b.velocity) < 1e-6


def test_an_objects_own_floor_friction_overrides_the_physics_default():
    """objects[].mu (a slippery object): it slides v0²/(2 μ g) on its own μ, the others keep mu_object."""
    from dataclasses import replace

    sc = scenario([("r1", (-1.5, 1.0, 0.0))], [("o1", (0.0, 0.0, 0.0), "cylinder"), ("o2", (0.0, 1.0, 0.0),
                                                                                      "cylinder")])
    sc = replace(sc, objects=(replace(sc.objects[0], mu=0.2), sc.objects[1]))
    w = World.from_scenario(sc, seed=1)
    v0 = 0.5
    for oid in ("o1", "o2"):
        w.objects[oid].velocity = (v0, 0.0)
    for _ in range(100):
        w.step(0.01)
    g = w.params.g
    slid = {oid: w.poses()[oid][0] for oid in ("o1", "o2")}
    assert abs(slid["o1"] - v0 ** 2 / (2 * 0.2 * g)) < 0.25 * v0 ** 2 / (2 * 0.2 * g)       # 6.4 cm
    assert abs(slid["o2"] - v0 ** 2 / (2 * w.params.mu_object * g)) < 0.25 * 0.019            # 1.9 cm


def test_drag_u1_moves_object_then_tail_slips_and_object_stops():
    w, at_stop, car = u1()
    x, y, th = w.poses()["o1"]
    d = math.hypot(x, y)
    assert 0.10 < d < 0.50, d                    # dissertation U1: 26.9 cm (σ ≈ 2.3 cm)
    assert x > 0.10                              # moved in the pull direction φ = 0
    assert abs(w.object_angle("o1")) > 1.0       # the wrapped tail rolls it (paper: 4.9 rad)
    # the car went on well past the object: the tail slipped off, the object stayed behind
    assert car[0] - x > 0.6
    assert math.hypot(x - at_stop[0], y - at_stop[1]) < 0.01
    vx, vy, om = w.velocities()["o1"]
    assert math.hypot(vx, vy) < 1e-3


def test_strike_u2_moves_object_further_than_drag_u1():
    w1, _, _ = u1()
    d1 = math.hypot(*w1.poses()["o1"][:2])
    w2 = u2()
    d2 = math.hypot(*w2.poses()["o1"][:2])
    assert 0.40 < d2 < 1.50, d2                  # dissertation U2: 80 cm (σ ≈ 11 cm)
    assert d2 > 1.8 * d1


@pytest.mark.parametrize("shape", ["square", "triangle", "star"])
def test_drag_works_for_polygon_objects_too(shape):
    w, _, _ = u1(shape)
    assert math.hypot(*w.poses()["o1"][:2]) > 0.05


def test_hook_attaches_when_armed_tows_object_and_releases_on_reverse():
    # ideal: an open-loop recipe (steer 0, then lock, no feedback) that must end exactly on the hook; the lab
    # profile's steering trim (steer_trim_sd 0.02 rad, alone) curves the approach and misses it
    w = one_object((-0.6, -0.23, 0.0), physics=IDEAL)
    v, lock = 0.4, w.params.max_steer
    run(w, {"r1": [(v, 0.0, dist_time(0.6, v), 1), (v, lock, arc_time(w, 2 * math.pi + 1.0, v), 1)]}, settle=0)
    assert w.hall("r1") == HALL_HOOKED
    run(w, {"r1": [(v, Hold(0.0), dist_time(1.5, v), 1)]}, settle=0.0)
    x_towed = w.poses()["o1"][0]
    assert x_towed > 0.9                         # a hooked object follows the car (U1 slips at ≈ 0.25 m)
    assert w.hall("r1") == HALL_HOOKED
    run(w, {"r1": [(-0.2, 0.0, 1.0, 0)]}, settle=0.3)   # disarm + reverse: the buckle opens
    assert w.sensors("r1")["hall"] == HALL_FREE
    released = w.poses()["o1"]
    # unwind: half a circle at lock against the winding direction, then drive off
    run(w, {"r1": [(0.3, -lock, arc_time(w, math.pi, 0.3), 0), (0.4, 0.0, 2.0, 0)]}, settle=1.0)
    after = w.poses()["o1"]
    assert math.hypot(after[0] - released[0], after[1] - released[1]) < 0.10
    assert math.hypot(*w.velocities()["o1"][:2]) < 1e-3
    assert w.hall("r1") == HALL_FREE


def test_unarmed_hook_never_attaches():
    w = one_object((-0.6, -0.23, 0.0))
    v, lock = 0.4, w.params.max_steer
    run(w, {"r1": [(v, 0.0, dist_time(0.6, v), 0), (v, lock, arc_time(w, 2 * math.pi + 1.0, v), 0)]}, settle=0)
    assert w.hall("r1") == HALL_FREE


def docked_pair(objects):
    """Two cars whose tail ends start touching: the magnets join on the first step."""
    sc = scenario([("r1", (-1.2, 0.82, math.pi / 2)), ("r2", (-1.2, -0.82, -math.pi / 2))], objects,
                  size=(6.0, 4.0))
    w = World.from_scenario(sc, seed=1)
    w.step(0.01)
    return w


CLUSTER = [(0.0, 0.0), (0.16, 0.0), (-0.16, 0.0), (0.0, 0.16), (0.0, -0.16)]


def test_two_docked_cars_tow_a_cluster_of_five_that_one_car_cannot():
    objs = [(f"o{i}", (x, y, 0.0), "cylinder") for i, (x, y) in enumerate(CLUSTER)]
    w = docked_pair(objs)
    assert w.docked_pairs() == [("r1", "r2")] and w.hall("r1") == w.hall("r2") == HALL_DOCKED
    rev = arc_time(w, math.pi / 2, 0.3)
    lock = w.params.max_steer
    pull = (0.4, Hold(0.0), dist_time(2.6, 0.4), 0)
    run(w, {"r1": [(-0.3, lock, rev, 0), pull], "r2": [(-0.3, -lock, rev, 0), pull]}, settle=1.0)
    assert w.docked_pairs() == [("r1", "r2")]                      # the magnets held under the load
    moved = [w.poses()[f"o{i}"][0] - CLUSTER[i][0] for i in range(5)]
    assert min(moved) > 0.4, moved

    # one car, best effort: wrap its 0.7 m tail around the cluster (perimeter ≈ 1.5 m) and pull
    sc = scenario([("r1", (-1.0, -0.45, 0.0))], objs, size=(6.0, 4.0))
    w1 = World.from_scenario(sc, seed=1)
    st = math.atan(w1.params.wheelbase / 0.45)
    run(w1, {"r1": [(0.4, Hold(0.0), 2.5, 0), (0.4, st, 2 * math.pi * 0.45 / 0.4, 0),
                    (0.4, Hold(0.0), 5.0, 0)]}, settle=1.0)
    moved1 = [math.hypot(w1.poses()[f"o{i}"][0] - CLUSTER[i][0], w1.poses()[f"o{i}"][1] - CLUSTER[i][1])
              for i in range(5)]
    assert sum(m > 0.3 for m in moved1) <= 1, moved1


@pytest.mark.parametrize("offset", [0.15, 0.25])
def test_dock_manoeuvre_joins_the_tail_ends(offset):
    """DOCK: r1 holds; r2 passes along r1's tail, U-turns at lock round its end and drives back:
    r2's tail slides round r1's tail end (tails collide) until the magnets meet."""
    sc = scenario([("r1", (0.0, 0.0, 0.0)), ("r2", (0.3, offset, math.pi))], [])
    w = World.from_scenario(sc, seed=1)
    v = 0.3
    run(w, {"r1": [(0.0, 0.0, 1.0, 0)],
            "r2": [(v, Hold(math.pi), dist_time(1.2, v), 0), (v, w.params.max_steer, arc_time(w, math.pi, v), 0),
                   (v, Hold(0.0), dist_time(1.0, v), 0)]}, settle=0.2)
    assert w.docked_pairs() == [("r1", "r2")]
    assert w.sensors("r1")["hall"] == w.sensors("r2")["hall"] == HALL_DOCKED


def test_magnets_split_when_one_car_drives_away_and_rejoin_only_after_separating():
    w = docked_pair([])
    run(w, {"r1": [(0.0, 0.0, 0.5, 0)], "r2": [(0.3, 0.0, 4.0, 0)]}, settle=0.2)   # r1 holds, r2 pulls
    assert w.docked_pairs() == []
    assert w.hall("r1") == w.hall("r2") == HALL_FREE


def test_car_does_not_collide_with_its_own_tail():
    # ideal: checks the odometry against the nominal lock circle 4πR to 5 cm; the lab's steering trim and grip
    # move that circle per run (a world property, not a self-collision)
    w = one_object((-1.5, 1.0, 0.0), physics=IDEAL)
    # two full circles at lock: the car drives over its own chain again and again
    run(w, {"r1": [(0.4, w.params.max_steer, arc_time(w, 4 * math.pi, 0.4), 0)]}, settle=0.2)
    s = w.sensors("r1")
    assert abs(s["odo"] - 4 * math.pi * w.params.turn_radius) < 0.05
    x, y, _ = w.poses()["r1"]
    assert math.hypot(x + 1.5, y - 1.0) < 0.05


def test_sensors_report_odometry_gyro_and_esc():
    # ideal: a sensor-model check that needs steer 0 to drive straight (gyro ≈ 0) at the commanded wheel speed
    # (rpm = v · rpm_per_mps); the lab's steering trim turns the car at 0.08 rad/s, its drive factor scales rpm
    w = one_object((-1.5, 1.0, 0.0), physics=IDEAL)
    run(w, {"r1": [(0.5, 0.0, 2.0, 0)]}, settle=0.0)
    s = w.sensors("r1")
    assert s["odo"] == pytest.approx(w.poses()["r1"][0] + 1.5, abs=0.02)
    assert abs(s["gyro"]) < 0.02 and s["hall"] == HALL_FREE
    assert s["esc"]["rpm"] == pytest.approx(0.5 * w.params.rpm_per_mps, rel=0.01)
    assert 6.0 < s["esc"]["volts"] <= w.params.battery_volts and s["esc"]["amps"] > 0
    w.set_command("r1", -0.3, 0.2, 0)
    for _ in range(200):
        w.step(0.01)
    s2 = w.sensors("r1")
    assert s2["odo"] < s["odo"] and s2["gyro"] < -0.1      # reversing with left steer turns clockwise
    chain = w.chain("r1")
    assert len(chain) == w.scenario.robot("r1").tail.links + 1
    length = sum(math.dist(a, b) for a, b in zip(chain, chain[1:], strict=False))
    assert length == pytest.approx(0.70, abs=0.01)


def test_physics_params_from_scenario_and_bad_input():
    w = one_object((-1.5, 1.0, 0.0), physics={"mu_object": 0.3, "max_steer": 0.5})
    assert w.params.mu_object == 0.3 and w.params.turn_radius == pytest.approx(0.16 / math.tan(0.5))
    with pytest.raises(BadInput, match="unknown parameter 'mu_objekt'"):
        one_object((-1.5, 1.0, 0.0), physics={"mu_objekt": 0.3})
    with pytest.raises(BadInput, match="dt"):
        PhysicsParams(dt=0.05).validate()
    with pytest.raises(BadInput, match="unknown robot id"):
        w.set_command("r9", 0.1, 0.0)
    with pytest.raises(BadInput, match="finite"):
        w.set_command("r1", float("nan"), 0.0)


def test_same_seed_gives_identical_trajectories():
    def trajectory(seed):
        sc = scenario([("r1", (-0.6, -0.23, 0.0))], [("o1", (0.0, 0.0, 0.0), "star")])
        w = World.from_scenario(sc, seed=seed)
        run(w, {"r1": [(0.4, 0.0, 1.5, 0), (0.4, 0.6, 4.0, 1), (1.0, -0.3, 2.0, 0)]}, settle=0.5)
        return w.state_digest(), w.sensors("r1")["gyro"], w.trail("r1")

    a, b = trajectory(7), trajectory(7)
    assert a == b
    c = trajectory(8)
    assert c[1] != a[1]                       # gyro noise follows the seed


def test_walls_and_concave_obstacles_stop_cars_and_tails():
    text = """schema = 1
[arena]
size = [3.0, 2.0]
obstacles = [ { polygon = [[0.5, -0.5], [1.0, -0.5], [1.0, 0.5], [0.5, 0.5], [0.5, 0.3], [0.8, 0.0], [0.5, -0.3]] } ]
[[robots]]
id = "r1"
pose = [-0.5, 0.0, 0.0]
[[robots]]
id = "r2"
pose = [0.0, 0.7, 1.5708]
[[goals]]
id = "g1"
position = [0.0, 0.0]
[task]
kind = "multi"
formula = "forall o. AT(o, g1)"
"""
    from groundstation.scenario import parse_scenario

    w = World.from_scenario(parse_scenario(text), seed=1)
    run(w, {"r1": [(0.5, 0.0, 4.0, 0)], "r2": [(0.5, 0.0, 3.0, 0)]}, settle=0.2)
    x1 = w.poses()["r1"][0]
    assert 0.3 < x1 < 0.8 - 0.11 + 0.02          # stopped in the notch of the concave obstacle
    y2 = w.poses()["r2"][1]
    assert 0.8 < y2 < 1.0 - 0.11 + 0.01          # stopped by the arena wall at y = 1.0

"""The car's cornering at its grip limit and the seeded run-to-run variation of the HIL world
(hil/params.py `yaw_grip_limit`, `drive_speed_sd`, `grip_run_sd`, `contact_mu_run_sd`, `steer_trim_sd`,
`profile`; calibration/README.md "Strike circle" and "Lab-like variability")."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hil_recipes import scenario

from groundstation.errors import BadInput
from hil.params import DEFAULT_PROFILE, PROFILES, PhysicsParams
from hil.world import World


def _world(seed: int = 1, **phys) -> World:
    sc = scenario([("r1", (0.0, 0.0, 0.0))], [("o1", (2.0, 1.7, 0.0), "cylinder")])
    return World.from_scenario(sc, seed=seed, params=replace(PhysicsParams(), **phys))


def _circle_radius(w: World, speed: float, seconds: float = 3.0) -> float:
    """Drive at steering lock and `speed` and fit a circle to the car's path after the first second."""
    pts = []
    t = 0.0
    while t < seconds:
        w.set_command("r1", speed, w.params.max_steer)
        w.step(0.01)
        t += 0.01
        if t > 1.0:
            pts.append(w.poses()["r1"][:2])
    p = np.asarray(pts)
    a = np.c_[2 * p, np.ones(len(p))]
    c = np.linalg.lstsq(a, (p ** 2).sum(1), rcond=None)[0]
    return float(math.sqrt(c[2] + c[0] ** 2 + c[1] ** 2))


def test_slow_car_at_lock_drives_the_lock_circle():
    w = _world()
    assert _circle_radius(w, 0.4) == pytest.approx(w.params.turn_radius, abs=0.01)


def test_fast_car_at_lock_understeers_onto_the_circle_its_grip_holds():
    """1.5 m/s on the 0.23 m lock circle needs 9.7 m/s²; the tyres give μ_r g = 7.8: the car runs wide, on
    v²/(μ_r g) = 0.29 m, as a real car at its grip limit does (it used to spin on 0.14 m, hitting the object)."""
    w = _world()
    grip = w.cars["r1"].traction / w.cars["r1"].robot.mass
    r = _circle_radius(w, 1.5)
    assert grip == pytest.approx(w.params.mu_robot * w.params.g)
    assert r == pytest.approx(1.5 ** 2 / grip, rel=0.05)
    assert _circle_radius(_world(yaw_grip_limit=0, motor_force_max=4.0), 1.5) < 0.2   # the old yaw servo


def test_profiles_select_the_variation_and_keys_override_them():
    assert PhysicsParams.from_table(None).profile == DEFAULT_PROFILE
    lab = PhysicsParams.from_table({"profile": "lab"})
    assert lab.profile == "lab"
    assert all(getattr(lab, k) == v for k, v in PROFILES["lab"].items())
    assert lab.drive_speed_sd > 0 and lab.floor_mu_body_sd > 0
    own = PhysicsParams.from_table({"profile": "lab", "drive_speed_sd": 0.0})
    assert own.drive_speed_sd == 0.0 and own.grip_run_sd == lab.grip_run_sd
    ideal = PhysicsParams.from_table({"profile": "ideal"})
    assert all(getattr(ideal, k) == 0.0 for k in PROFILES["lab"])


@pytest.mark.parametrize("table, words", [({"profile": "wild"}, "ideal, lab"), ({"profile": 3}, "name"),
                                          ({"drive_speed_sd": 0.5}, "0..0.3"), ({"steer_trim_sd": 0.3}, "0..0.1")])
def test_bad_profile_or_spread_is_refused_with_the_fix(table, words):
    with pytest.raises(BadInput, match=words.replace(".", r"\.")):
        PhysicsParams.from_table(table)


def _draws(w: World) -> tuple[float, float, float, float]:
    car = w.cars["r1"]
    return car.drive_k, car.traction, car.steer_trim, w._contact_k


def test_variation_is_seeded_and_each_source_keeps_its_own_draws():
    lab = dict(PROFILES["lab"])
    a, b, c = _draws(_world(5, **lab)), _draws(_world(5, **lab)), _draws(_world(6, **lab))
    assert a == b and a != c                                # same seed, same car; another seed, another
    assert _draws(_world(5)) == (1.0, _world(5).cars["r1"].traction, 0.0, 1.0)   # ideal: no variation
    # switching one source off leaves the other sources' values of the same seed unchanged (ablations
    # compare the same runs)
    d = _draws(_world(5, **{**lab, "drive_speed_sd": 0.0}))
    assert d[0] == 1.0 and d[1:] == a[1:]


def test_drive_speed_factor_scales_the_wheel_speed_and_trim_offsets_the_steering():
    w = _world(5, drive_speed_sd=0.04, steer_trim_sd=0.02)
    car = w.cars["r1"]
    w.set_command("r1", 0.4, 0.0)
    assert car.speed_cmd == pytest.approx(0.4 * car.drive_k) and car.drive_k != 1.0
    assert car.steer_cmd == pytest.approx(car.steer_trim) and car.steer_trim != 0.0
    w.set_command("r1", 0.4, 10.0)
    assert car.steer_cmd == pytest.approx(w.params.max_steer if car.steer_trim > 0 else w.params.max_steer
                                          + car.steer_trim)


def test_a_car_can_reverse_its_freshly_laid_tail_into_a_wall():
    """A straight pinned chain pushed end-on is a rigid strut in the solver; the laid chain's 0.002 rad bend
    (PhysicsParams.tail_lay_bend) lets it buckle, so the car backs 0.2 m with its tail end at the wall."""
    from groundstation.fleet.scripts import CarLimits, line_to
    from hil.inproc import InProcessCar
    from protocol import script as S

    for bend, ok in ((0.0, "failed"), (PhysicsParams().tail_lay_bend, "done")):
        sc = scenario([("r1", (-2.5 + 0.11 + 0.70 + 0.02, 0.0, 0.0))], [("o1", (1.0, 0.0, 0.0), "cylinder")])
        w = World.from_scenario(sc, seed=1, params=replace(PhysicsParams(), tail_lay_bend=bend))
        car = InProcessCar(w, "r1", target="o1")
        x0 = w.poses()["r1"][0]
        res = car.run(S.Script(1, [line_to(x0 - 0.2, 0.0, -0.3, 0.2, CarLimits())]), max_time=10)
        assert res.state == ok, (bend, res, w.poses()["r1"])

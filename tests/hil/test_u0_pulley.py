"""U0's pulley recipe (calibration/models/hil.json U0, calibration/README.md "U0: the pulley recipe"): the
wrap is laid loose enough not to push the object, the pull first takes up `take_up` of slack, and then
the object moves about d for the car's 2d, as eq 3.8's pulley (the old half-turn wrap towed it in a lasso
or pushed it with the car body: 1.2-1.6 d in the loop)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from groundstation.fleet.scripts import CarLimits, compile_robot_motion
from groundstation.planning.models import load_model
from groundstation.planning.motion import describe
from groundstation.scenario import Arena, Scenario, Task, load_scenario
from hil.inproc import InProcessCar
from hil.params import PhysicsParams
from hil.world import World

HIL = load_model("hil", tail_length=0.70, object_radius=0.075)


def test_the_pull_takes_up_the_slack_before_the_two_d():
    u0 = HIL.primitive("U0")
    g = u0.geometry
    assert g["take_up"] > 0.0 and g["pull_offset"] < g["wrap_radius"]
    d, phi, sense = 0.15, 0.7, -1
    m = describe(u0, (0.2, -0.3, 0.0), phi, sense, d, HIL)
    (drag,) = [s.segment for s in m.segments if s.phase == "u"]
    pull = (0.2 - math.sin(phi) * (-sense * g["pull_offset"]), -0.3 + math.cos(phi) * (-sense * g["pull_offset"]))
    assert math.dist((drag.x, drag.y), pull) == pytest.approx(g["take_up"] + 2 * d, abs=2e-4)
    assert m.geometry["drag_distance"] == pytest.approx(g["take_up"] + 2 * d)
    # the planner's end pose of u is the end of that line (one definition of the recipe)
    end = u0.motion_end_pose(np.array([[0.2, -0.3, 0.0]]), np.array([phi]), np.array([sense]), np.array([d]),
                             np.zeros((1, 3)))[0]
    assert math.dist(end[:2], (drag.x, drag.y)) < 2e-4
    # the time model counts the take-up as drag time too
    assert u0.duration(np.array([d]))[0] > u0.duration(np.array([0.0]))[0]


def _u0_run(d: float, seed: int, profile: str) -> tuple[float, float]:
    """One U0 in the physics world with the firmware executor in-process, object at the origin, phi = 0."""
    sc0 = load_scenario("paper_fig3_9")
    rng = np.random.default_rng(seed)
    u0 = HIL.primitive("U0")
    rm = describe(u0, (0.0, 0.0, 0.0), 0.0, u0.measured_sense, d, HIL)
    ax, ay, ah = rm.approach_pose
    start = (ax - 0.6 * math.cos(ah), ay - 0.6 * math.sin(ah), ah + rng.normal(0, 0.05))
    sc = Scenario(name="u0", arena=Arena(size=(8.0, 8.0)), robots=(replace(sc0.robots[0], id="r", pose=start),),
                  objects=(replace(sc0.objects[0], id="o", pose=(0.0, 0.0, 0.0)),), goals=(), task=Task(kind="single"))
    w = World.from_scenario(sc, seed, PhysicsParams.from_table({"profile": profile}))
    w.bend_tail("r", rng, 0.12)
    car = InProcessCar(w, "r", target="o")
    res = car.run(compile_robot_motion(rm, start, 1, CarLimits(turning_radius=HIL.robot.turning_radius)).script,
                  max_time=40.0)
    assert res.state == "done", res
    car.idle(2.0)
    ox, oy, _ = w.poses()["o"]
    return ox, oy


@pytest.mark.parametrize("d", [0.10, 0.20])
def test_u0_moves_the_object_about_d_on_the_lab_profile(d):
    """Measured (in-process, lab profile, seeds 1-3): 0.89-0.91 d, |y| <= 3 cm; the loop: 0.87-0.88 d."""
    x, y = _u0_run(d, 1, "lab")
    assert 0.8 * d <= x <= 1.2 * d, (x, d)
    assert abs(y) < 0.04, y

"""Scenario loader: shipped scenarios load; bad input names file, line and key."""

import math

import pytest

from groundstation.errors import BadInput
from groundstation.scenario import builtin_scenarios, load_scenario, parse_scenario

MINIMAL = """
schema = 1
[arena]
size = [3.0, 3.0]
[[robots]]
id = "r1"
pose = [0.0, 0.0, 0.0]
[[objects]]
id = "o1"
pose = [0.5, 0.0, 0.0]
[[goals]]
id = "g1"
position = [1.0, 1.0]
[task]
kind = "single"
"""


def test_every_shipped_scenario_loads():
    names = builtin_scenarios()
    assert "paper_fig3_9" in names
    for n in names:
        sc = load_scenario(n)
        assert sc.robots and sc.goals


def test_default_is_the_dissertation_task():
    sc = load_scenario(None)
    o = sc.object(sc.task.object)
    g = sc.goal(sc.task.goal)
    assert o.pose == (-1.0, 1.0, 0.0)
    assert g.position == (1.0, -1.0) and math.isclose(g.heading, math.pi, abs_tol=1e-4)
    assert sc.planner.variant == "adjustable+replanning"


def test_single_task_fills_in_the_only_object_and_goal():
    sc = parse_scenario(MINIMAL)
    assert sc.task.object == "o1" and sc.task.goal == "g1"


@pytest.mark.parametrize(
    "edit, words",
    [
        (("pose = [0.5, 0.0, 0.0]", "pose = [nan, 0.0, 0.0]"), ["objects[0].pose", "finite", ":10"]),
        (("size = [3.0, 3.0]", "size = [3.0, 3.0]\ncolour = 1"), ["arena.colour", "unknown key"]),
        (("position = [1.0, 1.0]", "position = [9.0, 1.0]"), ["outside the arena"]),
        (("pose = [0.0, 0.0, 0.0]", "pose = \"here\""), ["robots[0].pose", "list of 3"]),
        (("kind = \"single\"", "kind = \"many\""), ["task.kind", "single, multi"]),
        (("pose = [0.5, 0.0, 0.0]", "pose = [0.5, 0.0, 0.0]\nmu = 0"), ["objects[0].mu", "> 0"]),
        (("pose = [0.5, 0.0, 0.0]", "pose = [0.5, 0.0, 0.0]\nmu = 5.0"), ["objects[0].mu", "<= 2.0"]),
        (("pose = [0.5, 0.0, 0.0]", "pose = [0.5, 0.0, 0.0]\nmu = \"low\""), ["objects[0].mu", "number"]),
    ],
)
def test_bad_input_is_named(edit, words):
    text = MINIMAL.replace(*edit)
    with pytest.raises(BadInput) as ei:
        parse_scenario(text)
    for w in words:
        assert w in str(ei.value)


def test_object_friction_is_optional_per_object():
    assert parse_scenario(MINIMAL).objects[0].mu is None           # the HIL's [hil.physics] mu_object
    sc = parse_scenario(MINIMAL.replace("pose = [0.5, 0.0, 0.0]", "pose = [0.5, 0.0, 0.0]\nmu = 0.17"))
    assert sc.objects[0].mu == 0.17


def test_unknown_scenario_name_lists_the_shipped_ones():
    with pytest.raises(BadInput, match="paper_fig3_9"):
        load_scenario("no_such_scenario")

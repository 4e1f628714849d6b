"""A depot, not a pile (scenario_check): cars that start "at" one spot are parked apart; cars that overlap
are refused with the layout as the fix; a single hook needs a tail long enough to buckle (task_setup)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from groundstation.errors import BadInput
from groundstation.mocct.recipes import HOOK_REACH, shape_perimeter
from groundstation.scenario import load_scenario, parse_scenario
from groundstation.scenario_check import (
    CAR_SIZE,
    DEPOT_SPACING,
    _car_corners,
    _polys_overlap,
    check_hook_tails,
    check_scenario,
    depot_poses,
)

F3 = Path(load_scenario("paper_f3").source)


def _pile(text: str) -> str:
    """paper_f3 as the dissertation words it: all four cars on g1 (-1.5, 0)."""
    return re.sub(r"pose = \[-1\.50, -?0\.\d+, 0\.00\]", "pose = [-1.50, 0.00, 0.00]", text)


def test_paper_f3_parks_its_four_cars_in_the_depot_at_g1():
    sc = load_scenario("paper_f3")
    g1 = sc.goal("g1").position
    assert [c for r in sc.robots for c in r.pose] == pytest.approx([c for p in depot_poses(g1, 4) for c in p])
    # the dissertation's meaning: the row is centred on g1 and every car faces the arena centre
    cx = sum(r.pose[0] for r in sc.robots) / 4
    cy = sum(r.pose[1] for r in sc.robots) / 4
    assert math.dist((cx, cy), g1) < 1e-6
    assert all(r.pose[2] == pytest.approx(math.atan2(-g1[1], -g1[0]), abs=1e-4) for r in sc.robots)
    length, width = CAR_SIZE[0](sc)
    bodies = [_car_corners(r.pose, length, width) for r in sc.robots]
    assert not any(_polys_overlap(a, b) for i, a in enumerate(bodies) for b in bodies[i + 1:])


def test_depot_row_runs_across_the_heading():
    row = depot_poses((1.0, 1.0), 3)
    th = row[0][2]
    assert th == pytest.approx(math.atan2(-1.0, -1.0), abs=1e-4)
    for a, b in zip(row, row[1:], strict=False):
        assert math.dist(a[:2], b[:2]) == pytest.approx(DEPOT_SPACING, abs=2e-3)
        # the step between neighbours is perpendicular to the heading
        assert (b[0] - a[0]) * math.cos(th) + (b[1] - a[1]) * math.sin(th) == pytest.approx(0.0, abs=2e-3)
    assert depot_poses((0.0, 0.0), 1) == [(0.0, 0.0, 0.0)]


def test_a_pile_of_cars_is_refused_with_the_depot_as_the_fix():
    text = _pile(F3.read_text())
    sc = parse_scenario(text, F3)
    with pytest.raises(BadInput) as exc:
        check_scenario(sc, text)
    msg = str(exc.value)
    assert f"{F3}:" in msg and "robots[1].pose" in msg and "has the start pose of robot r1" in msg
    # the fix names every car's depot pose; applying it gives a valid file
    fixes = dict(re.findall(r"robots\[(\d)\]\.pose = (\[[^\]]+\])", msg))
    assert sorted(fixes) == ["0", "1", "2", "3"]
    lines = text.splitlines()
    k = 0
    for i, line in enumerate(lines):
        if line.startswith("pose = [-1.50, 0.00"):
            lines[i] = f"pose = {fixes[str(k)]}"
            k += 1
    fixed = "\n".join(lines) + "\n"
    check_scenario(parse_scenario(fixed, F3), fixed)


def test_overlapping_cars_are_refused_like_an_object_on_a_car():
    """Side by side 8.5 cm apart (a 13 cm wide car): their long edges only meet at corners, yet they overlap."""
    text = F3.read_text().replace("pose = [-1.50, -0.235, 0.00]", "pose = [-1.50, -0.62, 0.00]")
    with pytest.raises(BadInput, match=r"robots\[1\]\.pose: robot r2 .* overlaps robot r1 .* move one of them"):
        check_scenario(parse_scenario(text, F3), text)


def test_a_tail_too_short_to_hook_is_refused_before_execution():
    """The dissertation's L = 0.5 m with these 7.5 cm cylinders: planning is fine, sim/run refuse it."""
    text = F3.read_text().replace("tail = { length = 0.70, mass = 0.035 }", "tail = { length = 0.50, mass = 0.025 }")
    sc = parse_scenario(text, F3)
    check_scenario(sc, text)                          # valid to plan
    need = shape_perimeter("cylinder", 0.075) + HOOK_REACH
    with pytest.raises(BadInput, match=rf"robots\[0\]\.tail\.length: .*at least {need:.2f} m.*task\.mode = \"pair\""):
        check_hook_tails(sc, text)
    pair = text.replace('mode = "both"', 'mode = "pair"')
    check_hook_tails(parse_scenario(pair, F3), pair)  # a docked pair joins both tails
    check_hook_tails(load_scenario("paper_f3"))       # the shipped 0.70 m tails hook

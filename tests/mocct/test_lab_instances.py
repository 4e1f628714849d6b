"""§4.5.1's random family made executable (`instances.lab_instance`): seeded, valid, within its ranges."""

from __future__ import annotations

import math
import tomllib

import pytest

from groundstation.errors import BadInput
from groundstation.mocct.formula import parse_formula
from groundstation.mocct.instances import (
    CAR_GAP,
    GOAL_CLEAR,
    LAB_SHAPES,
    OBJECT_GAP,
    TAIL_CLEAR,
    _point_seg,
    _seg_seg,
    lab_instance,
)
from groundstation.mocct.plan import execution_algo, plan_for_execution
from groundstation.scenario_check import check_hook_tails, check_scenario
from hil.study.spec import parse_study
from hil.study.trial import multi_instance

SEEDS = range(1, 41)


def test_same_seed_same_instance_other_seed_other() -> None:
    assert lab_instance(7) == lab_instance(7)
    assert lab_instance(7) != lab_instance(8)


@pytest.mark.parametrize("seed", SEEDS)
def test_instances_valid_and_within_ranges(seed: int) -> None:
    import numpy as np

    sc = lab_instance(seed)
    check_scenario(sc, "")                       # the shipped rules: inside the walls, no overlap, formula parses
    check_hook_tails(sc, "")                     # 1 m tails hook a 7.5 cm cylinder alone
    assert 6 <= len(sc.objects) <= 10 and 2 <= len(sc.robots) <= 4
    assert sc.arena.size == (5.0, 5.0) and sc.task.capacity_single == 1 and sc.task.capacity_pair == 3
    assert sc.name.split("-")[1] in LAB_SHAPES
    parse_formula(sc.task.formula or "", {o.id: o.labels for o in sc.objects}, tuple(g.id for g in sc.goals))
    for e in (*sc.objects, *sc.robots):          # the 3 m x 3 m region of §4.5.1
        assert max(abs(e.pose[0]), abs(e.pose[1])) <= 1.5
    for i, a in enumerate(sc.objects):
        assert all(math.dist(a.pose[:2], g.position) >= GOAL_CLEAR - 1e-3 for g in sc.goals)
        assert all(math.dist(a.pose[:2], b.pose[:2]) >= OBJECT_GAP - 1e-3 for b in sc.objects[i + 1:])
    tails = []
    for r in sc.robots:                          # the start tail lies straight behind the car, clear
        u = np.array([math.cos(r.pose[2]), math.sin(r.pose[2])])
        c = np.array(r.pose[:2])
        root, end = c - 0.13 * u, c - (0.13 + r.tail.length) * u
        assert np.all(np.abs(end) <= 2.5 - TAIL_CLEAR + 1e-3)
        assert all(_point_seg(np.array(o.pose[:2]), root, end) >= o.size + TAIL_CLEAR - 2e-3 for o in sc.objects)
        for c2, r2, e2 in tails:
            assert math.dist(c, c2) >= CAR_GAP - 1e-3 and _seg_seg(root, end, r2, e2) >= TAIL_CLEAR - 2e-3
        tails.append((c, root, end))


def test_every_shape_and_the_ranges_are_drawn() -> None:
    scs = [lab_instance(s) for s in SEEDS]
    assert {sc.name.split("-")[1] for sc in scs} == set(LAB_SHAPES)
    assert {len(sc.objects) for sc in scs} == set(range(6, 11))
    assert {len(sc.robots) for sc in scs} == {2, 3, 4}


def test_fixed_sizes_and_bad_arguments() -> None:
    sc = lab_instance(3, n=6, m=2, shapes=("F3",), tail=0.7)
    assert (len(sc.objects), len(sc.robots), len(sc.goals)) == (6, 2, 3)
    assert all(r.tail.length == 0.7 and r.tail.mass == pytest.approx(0.035) for r in sc.robots)
    with pytest.raises(ValueError, match="shape"):
        lab_instance(1, shapes=("F9",))
    with pytest.raises(ValueError, match="no placement"):
        lab_instance(1, n=10, m=4, region=1.0, tries=3)
    with pytest.raises(BadInput, match="cannot hook"):    # a tail the design rule refuses is never generated
        lab_instance(1, tail=0.5)


def test_execution_planner_answers_every_instance_quickly() -> None:
    """A* only where it is quick (<= 8 objects, <= 2 robots); a 4-car instance plans with ONS."""
    for s in (1, 4, 9):
        sc = lab_instance(s)
        plan = plan_for_execution(sc)
        assert plan.algo == execution_algo(sc) and plan.steps
    assert execution_algo(lab_instance(9)) == "ons"        # 8 objects, 4 cars: A* expands 23 states a minute


STUDY = """schema = 1
name = "rm"
kind = "sim_multi"
trials = 2
seed = 5
[[axis.family]]
label = "random"
random = { n = [6, 8], m = 2, shapes = ["F1", "F2"], tail = 0.7 }
"""


def test_study_cell_runs_the_instance_of_the_trial_seed() -> None:
    study = parse_study(tomllib.loads(STUDY), "rm.toml")
    cell = study.cells[0]
    assert study.kind == "sim_multi" and cell.scenario == ""
    sc = multi_instance(cell, 6)
    assert sc == lab_instance(6, n=(6, 8), m=2, shapes=("F1", "F2"), tail=0.7)
    assert 6 <= len(sc.objects) <= 8 and len(sc.robots) == 2


@pytest.mark.parametrize(("entry", "words"), [
    ('random = { n = [10, 6] }', "range"),
    ('random = { shapes = ["F7"] }', "shapes"),
    ('random = { k = 3 }', "any of"),
    ('random = { c2 = 0 }', "c2"),
])
def test_bad_random_family_names_the_key(entry: str, words: str) -> None:
    text = STUDY.replace('random = { n = [6, 8], m = 2, shapes = ["F1", "F2"], tail = 0.7 }', entry)
    with pytest.raises(BadInput, match=words):
        parse_study(tomllib.loads(text), "rm.toml")


def test_a_resumed_trial_starts_from_an_empty_folder(tmp_path) -> None:
    """A study killed mid-trial leaves a torn run folder; the resumed trial clears it (it was refused by
    `--out` and recorded as an executor error)."""
    from hil.study.trial import fresh_folder

    torn = tmp_path / "trials" / "c00-t007"
    torn.mkdir(parents=True)
    (torn / "events.jsonl").write_text("{}\n")
    assert fresh_folder(torn) == torn and not torn.exists()
    assert fresh_folder(tmp_path / "new") == tmp_path / "new"

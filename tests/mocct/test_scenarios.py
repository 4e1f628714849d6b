"""The dissertation's scenarios, the CLI contract, plots, obstacles and mass capacities."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from groundstation.cli import main
from groundstation.errors import BadInput
from groundstation.mocct import plan_multi
from groundstation.mocct.capacity import tail_guideline
from groundstation.mocct.model import build_problem
from groundstation.scenario import load_scenario
from tests.mocct.checker import at, replay

SHIPPED = ["paper_fig4_6", "paper_f2", "paper_f2b", "paper_f3"]


def _check(plan, sc):
    P = build_problem(sc, plan.mode)
    return replay(plan, sc, P.dock_cost, P.split_cost)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_validate_and_carry_tags(name):
    sc = load_scenario(name)
    assert sc.task.kind == "multi" and sc.task.formula
    assert sorted(m.id for m in sc.markers) == [0, 1, 2, 3]
    assert all(r.tag and r.tag.id >= 20 for r in sc.robots)
    assert all(o.tag and o.tag.id >= 40 and o.tag.size == 0.10 for o in sc.objects)
    assert "READ OFF THE FIGURE" in Path(sc.source).read_text()


def test_fig4_6_modes_fast_and_transition_counts_match_dissertation():
    sc = load_scenario("paper_fig4_6")
    steps = {}
    for mode in ("single", "pair", "both"):
        for algo in ("ons", "basic"):
            t0 = time.process_time()  # CPU time: robust to a loaded CI machine
            plan = plan_multi(sc, algo, mode=mode)
            assert time.process_time() - t0 <= 1.0, (mode, algo)
            assert plan.satisfied and at(_check(plan, sc), "g1") == {o.id for o in sc.objects}
            steps[mode, algo] = len(plan.steps)
    # Dissertation §4.5.3.4: K = 4 (single-only), 3 (pair-only), 2 (both)
    assert steps["single", "basic"] == 4 and steps["pair", "basic"] == 3 and steps["both", "basic"] == 2
    both = plan_multi(sc, "basic", mode="both")
    assert [len(a.objects) for a in both.steps[-1] if a.op == "transfer"] == [5]  # the pair drags five


def test_f3_ons_under_five_seconds_and_satisfies_f3():
    sc = load_scenario("paper_f3")
    t0 = time.process_time()
    plan = plan_multi(sc, "ons")
    assert time.process_time() - t0 <= 5.0
    where = _check(plan, sc)
    n1, n2, n3 = (len(at(where, g)) for g in ("g1", "g2", "g3"))
    assert 0 < n2 < n1 and n3 == n1 + n2
    assert plan.lower_bound is not None and plan.lower_bound <= plan.cost


@pytest.mark.parametrize("name", ["paper_f2", "paper_f2b"])
def test_f2_basic_is_optimal_and_satisfies_f2(name):
    sc = load_scenario(name)
    basic, ons = plan_multi(sc, "basic"), plan_multi(sc, "ons")
    assert ons.cost >= basic.cost - 1e-9
    for plan in (basic, ons):
        where = _check(plan, sc)
        pink = {o.id for o in sc.objects if "PINK" in o.labels}
        assert len(at(where, "g1")) == 4 and len(at(where, "g1") & pink) >= 2


def test_cli_json_contract(capsys, tmp_path):
    png = tmp_path / "plan.png"
    assert main(["plan", "multi", "paper_fig4_6", "--algo", "ons", "--json", "--plot", str(png)]) == 0
    doc = json.loads(capsys.readouterr().out)
    for key in ("cost", "expanded_states", "planning_time_s", "steps", "final_sites", "satisfied"):
        assert key in doc
    assert doc["satisfied"] is True and doc["final_sites"]["o1"] == "g1"
    ops = {a["op"] for step in doc["steps"] for a in step}
    assert {"transit", "transfer", "dock"} <= ops
    for step in doc["steps"]:
        for a in step:
            assert set(a) >= {"robots", "op", "from", "to", "objects"}
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


def _scenario(tmp_path: Path, formula: str, extra: str = "", objects: str | None = None) -> Path:
    objs = objects or """
[[objects]]
id = "o1"
pose = [-1.0, 0.0, 0.0]
labels = ["PINK"]
[[objects]]
id = "o2"
pose = [0.0, 1.0, 0.0]
labels = ["PINK"]
"""
    text = f"""schema = 1
name = "t"
[arena]
size = [4.0, 4.0]
{extra}
[[robots]]
id = "r1"
pose = [-1.5, -1.5, 0.0]
[[robots]]
id = "r2"
pose = [1.5, -1.5, 0.0]
{objs}
[[goals]]
id = "g1"
position = [1.0, 0.0]
[task]
kind = "multi"
formula = "{formula}"
capacity = {{ single = 1, pair = 3 }}
"""
    p = tmp_path / "t.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("formula,needle", [
    ("NUM(g1) = 3", "cannot be satisfied"),
    ("forall o. RED(o) -> AT(o, g1)", "unknown label 'RED'"),
    ("AT(o1, g7)", "unknown goal 'g7'"),
    ("AT(q, g1)", "unknown variable"),
    ("AT(o1, g1) &", "column"),
])
def test_cli_rejects_bad_formulas_with_exit_2(tmp_path, capsys, formula, needle):
    path = _scenario(tmp_path, formula)
    assert main(["plan", "multi", str(path)]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_obstacle_removes_transfer(tmp_path):
    wall = 'obstacles = [ { polygon = [[-0.2, -0.6], [0.2, -0.6], [0.2, 0.6], [-0.2, 0.6]] } ]'
    # o1 -> g1 crosses the wall: AT(o1, g1) is unreachable, o2 (above the wall) still fine
    with pytest.raises(BadInput, match="no plan"):
        plan_multi(_scenario(tmp_path, "AT(o1, g1)", wall), "basic")
    plan = plan_multi(_scenario(tmp_path, "AT(o2, g1)", wall), "basic")
    assert plan.satisfied and plan.final_sites["o2"] == "g1"


def test_working_boundary_blocks_cluttered_hook(tmp_path):
    objs = """
[[objects]]
id = "o1"
pose = [-1.0, 0.0, 0.0]
labels = ["PINK"]
[[objects]]
id = "o2"
pose = [-1.13, 0.0, 0.0]
size = 0.04
labels = ["YELLOW"]
"""
    path = _scenario(tmp_path, "AT(o1, g1) & !AT(o2, g1)", objects=objs)
    # o2 sits inside o1's working boundary (0.15 m) without touching it and must not come along: no
    # feasible transfer
    with pytest.raises(BadInput):
        plan_multi(path, "basic")
    both = plan_multi(_scenario(tmp_path, "AT(o1, g1)", objects=objs), "basic")
    assert set(both.final_sites.values()) == {"g1"}  # a pair skims both together


def test_tail_guideline_eqs_4_13_to_4_16():
    light = tail_guideline((0.7,), (0.035,), (0.7,), 0.030, 2 * math.pi * 0.075)
    assert light.ok
    heavy = tail_guideline((0.7,), (0.035,), (0.7,), 0.8, 2 * math.pi * 0.075)
    assert not heavy.ok and "4.13" in heavy.reason
    pair = tail_guideline((0.7, 0.7), (0.035, 0.035), (0.7, 0.7), 0.8, 2 * math.pi * 0.075)
    assert pair.ok and math.isclose(pair.pull, 2 * light.pull)
    short = tail_guideline((0.3,), (0.015,), (0.7,), 0.03, 2 * math.pi * 0.075)
    assert not short.ok and "4.14" in short.reason
    stiff = tail_guideline((0.7, 0.3), (0.035, 0.015), (0.7, 0.7), 0.03, 0.4, kappas=(0.3, 0.1))
    assert math.isclose(stiff.length_needed, max(0.4 + 0.4, 2 * math.pi * (0.7 * 0.3 + 0.3 * 0.1)))


def test_mass_capacity_needs_a_pair_for_heavy_object(tmp_path):
    objs = """
[[objects]]
id = "o1"
pose = [-1.0, 0.0, 0.0]
mass = 0.8
labels = ["PINK"]
"""
    path = _scenario(tmp_path, "AT(o1, g1)", objects=objs)
    path.write_text(path.read_text().replace("capacity = { single = 1, pair = 3 }",
                                             'capacity = { single = 1, pair = 3, kind = "mass" }'))
    plan = plan_multi(path, "basic")
    assert [len(a.robots) for s in plan.steps for a in s if a.op == "transfer"] == [2]
    with pytest.raises(BadInput):
        plan_multi(path, "basic", mode="single")


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "groundstation.cli", "plan", "multi", "paper_f2", "--algo", "ons"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "satisfied=True" in out.stdout


def test_ons_falls_back_when_its_cheapest_arrangement_is_blocked(tmp_path):
    wall = 'obstacles = [ { polygon = [[0.65, -0.6], [0.85, -0.6], [0.85, 0.1], [0.65, 0.1]] } ]'
    objs = """
[[objects]]
id = "o1"
pose = [0.45, -0.3, 0.0]
labels = ["PINK"]
[[objects]]
id = "o2"
pose = [0.0, 1.0, 0.0]
labels = ["PINK"]
"""
    path = _scenario(tmp_path, "NUM(g1) >= 1", wall, objects=objs)
    for algo in ("ons", "basic", "anytime"):
        plan = plan_multi(path, algo, time_limit=10)
        assert plan.final_sites == {"o1": "o1", "o2": "g1"}, algo


def _transfers(plan):
    return [[(len(a.robots), sorted(a.objects)) for a in step if a.op == "transfer"] for step in plan.steps]


def test_f2_plans_reproduce_figures_4_2_and_4_12():
    # Figure 4.2(c)(d): two solo robots bring o1 and o4, then a pair brings o2 and o3
    a = plan_multi("paper_f2", "basic")
    assert _transfers(a) == [[(1, ["o1"]), (1, ["o4"])], [(2, ["o2", "o3"])]]
    # Figure 4.12(c)(d): a pair brings o1 and o5, then o2 and o3
    b = plan_multi("paper_f2b", "basic")
    assert _transfers(b) == [[(2, ["o1", "o5"])], [(2, ["o2", "o3"])]]


def test_ons_does_not_merge_objects_that_must_end_apart(tmp_path):
    objs = """
[[objects]]
id = "o1"
pose = [-1.0, 0.0, 0.0]
labels = ["PINK"]
[[objects]]
id = "o2"
pose = [-0.6, 0.0, 0.0]
labels = ["PINK"]
"""
    path = _scenario(tmp_path, "AT(o1, g1) & AT(o2, g2)", objects=objs)
    path.write_text(path.read_text().replace('[task]', '[[goals]]\nid = "g2"\nposition = [0.0, -1.5]\n\n[task]')
                    .replace('kind = "multi"', 'kind = "multi"\nmode = "pair"'))
    sc = load_scenario(path)
    for algo in ("ons", "basic"):
        plan = plan_multi(sc, algo)
        assert plan.final_sites == {"o1": "g1", "o2": "g2"}
        assert all(len(a.objects) == 1 for s in plan.steps for a in s if a.op == "transfer")
        _check(plan, sc)

"""Issue 17: MOCCT at scale — the goal-count table, ONS's bounded greedy search, progress and --time-limit.

Every plan is checked from its final sites by counting objects per goal here (not with the planner's
formula code) and replayed by the independent checker."""

from __future__ import annotations

import io
import json
import math
import random
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from groundstation.mocct import SearchLimit, plan_multi
from groundstation.mocct.cli import Progress
from groundstation.mocct.formula import START, parse_formula
from groundstation.mocct.goals import GoalOracle
from groundstation.mocct.instances import F3, f3_family
from groundstation.mocct.model import build_problem
from groundstation.mocct.ons import GREEDY_LEVELS
from groundstation.mocct.plan import ons_dive_after
from groundstation.mocct.space import Space
from tests.mocct.checker import at, replay

F3_SMALL = "0 < NUM(g2) & NUM(g2) < NUM(g1) & NUM(g3) >= 1"  # F3's shape for 5 objects (F3 needs >= 6)


def _counts(where: dict[str, str]) -> tuple[int, int, int]:
    return tuple(len(at(where, g)) for g in ("g1", "g2", "g3"))


def _f3_ok(where: dict[str, str]) -> bool:
    n1, n2, n3 = _counts(where)
    return 0 < n2 < n1 and n3 == n1 + n2


def _f3_small_ok(where: dict[str, str]) -> bool:
    n1, n2, n3 = _counts(where)
    return 0 < n2 < n1 and n3 >= 1


def _replay(plan, sc):
    P = build_problem(sc, plan.mode)
    return replay(plan, sc, P.dock_cost, P.split_cost)


# -- the count table ------------------------------------------------------------------------------------
FORMULAS = [
    (F3, ("g1", "g2", "g3")),
    ("NUM(g1) = 4 & COUNT(o: PINK(o) & AT(o, g1)) >= 2", ("g1",)),
    ("forall o. PINK(o) -> AT(o, g1)", ("g1",)),
    ("NUM(g1) = 2 & COUNT(o: PINK(o) & AT(o, g1)) >= 1 & NUM(g2) >= 1", ("g1", "g2")),
    ("forall o, p. AT(o, g1) & AT(p, g1) & o != p -> PINK(o) | PINK(p)", ("g1", "g2")),
]


@pytest.mark.parametrize("text,goals", FORMULAS)
def test_count_table_agrees_with_z3_on_random_layouts(text, goals):
    objs = {f"o{i}": ("PINK",) if i % 3 else ("YELLOW",) for i in range(7)}
    f = parse_formula(text, objs, goals)
    table, z3only = GoalOracle(f), GoalOracle(f, use_table=False)
    assert table.table is not None and z3only.table is None
    rng = random.Random(7)
    names = list(objs)
    answers = set()
    for trial in range(150):
        rng.shuffle(names)
        groups, i = [], 0
        while i < len(names):
            k = rng.choice([1, 1, 1, 2, 3])
            members = tuple(names[i:i + k])
            i += k
            where = rng.choice(["start", "goal", ("fixed", START), ("fixed", rng.randrange(len(goals)))])
            groups.append((members, "goal" if where == "start" and k > 1 else where))
        layout = frozenset(groups)
        sat = table.satisfiable(layout)
        answers.add(sat)
        assert sat == z3only.satisfiable(layout), layout
        current = {o: (START if w == "start" else w[1] if isinstance(w, tuple) else 0) for m, w in groups for o in m}
        weight = {o: rng.random() for o in names}
        assert table.min_max_move(layout, current, weight) == z3only.min_max_move(layout, current, weight)
        if trial < 20:
            assert table.must_move(layout, current) == z3only.must_move(layout, current)
    assert answers == {True, False}  # the layouts exercise both answers
    assert z3only.checks > 0 and table.checks == 0  # the table answered without z3


def test_formula_naming_an_object_keeps_z3():
    objs = {"o1": ("PINK",), "o2": ("PINK",)}
    oracle = GoalOracle(parse_formula("AT(o1, g1) & NUM(g1) = 1", objs, ("g1",)))
    assert oracle.table is None
    assert oracle.initially_satisfiable()


def test_count_table_cheapest_arrangement_matches_z3_optimize():
    objs = {f"o{i}": ("PINK",) for i in range(8)}
    f = parse_formula(F3, objs, ("g1", "g2", "g3"))
    rng = random.Random(3)
    cost = {o: [0.0] + [round(rng.uniform(0.1, 3.0), 3) for _ in range(3)] for o in objs}

    def total(arr):
        return sum(cost[o][arr[o] + 1] for o in objs)

    a = GoalOracle(f).cheapest_arrangement(cost)
    b = GoalOracle(f, use_table=False).cheapest_arrangement(cost)
    assert f.holds(a) and f.holds(b)
    assert math.isclose(total(a), total(b), abs_tol=1e-6)


# -- optimality on small instances ------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(2))
def test_exact_and_basic_agree_on_random_five_object_count_instances(seed):
    sc = f3_family(5, 2, seed=seed)
    sc = replace(sc, task=replace(sc.task, formula=F3_SMALL))
    exact, basic, ons = plan_multi(sc, "exact"), plan_multi(sc, "basic"), plan_multi(sc, "ons")
    assert math.isclose(exact.cost, basic.cost, rel_tol=1e-9), (exact.cost, basic.cost)
    assert ons.cost >= exact.cost - 1e-9
    assert ons.lower_bound <= exact.cost + 1e-9
    for plan in (exact, basic, ons):
        assert _f3_small_ok(_replay(plan, sc))


# -- ONS at scale: bounded, valid -------------------------------------------------------------------------
@pytest.mark.parametrize("n,m,seeds", [(10, 4, range(4)), (20, 6, range(2))])
def test_ons_on_the_issue_family_is_valid_and_bounded(n, m, seeds):
    for seed in seeds:
        sc = f3_family(n, m, seed=seed)
        plan = plan_multi(sc, "ons")
        where = _replay(plan, sc)
        assert _f3_ok(where), (seed, _counts(where))
        assert plan.satisfied and plan.lower_bound <= plan.cost
        # greedy commitment: a weighted A* budget linear in n + m, then a dive of at most n steps
        assert plan.expanded_states <= ons_dive_after(n, m) + n


def test_greedy_step_builder_is_polynomial_where_enumeration_explodes():
    P = build_problem(f3_family(20, 6, seed=0))
    space = Space(P, ons=True, target=None)
    root = space.root()
    bundles = space.bundles(root)
    solo = [((site,), g) for site in bundles for g in P.destinations()]
    pairs = space.pair_tasks(root, bundles, P.destinations())
    assert space._enumeration_size(len(solo), len(pairs)) > space.joint_cap  # C(60, 6) x ... joint steps
    children = list(space.successors(root))
    assert space.greedy_nodes == 1
    # at most one child per task (its cheapest unit) plus two per cost threshold
    assert 0 < len(children) <= len(solo) + len(pairs) + 2 * GREEDY_LEVELS
    assert space._unit_sets is None  # the exponential list of unit sets was never built


def test_ons_recommits_when_the_cheapest_arrangement_is_blocked():
    """A short wall between o1 and g1: F3's cheapest arrangement sends o1 to g1 (o3 stays); ONS
    commits again without that move (o2, o3 to g1, o1 stays) instead of searching uncommitted."""
    from groundstation.scenario import Arena, Goal, Object, Obstacle, Robot, Scenario, Tail, Task

    pts = {"o1": (0.4, 0.0), "o2": (1.0, 0.8), "o3": (1.0, -0.8), "o4": (-1.0, 0.4), "o5": (-0.4, -1.0),
           "o6": (-1.3, -0.5), "o7": (-1.3, -1.3)}
    wall = Obstacle(((0.68, -0.15), (0.72, -0.15), (0.72, 0.15), (0.68, 0.15)))
    sc = Scenario(
        name="walled-f3", arena=Arena(size=(3.0, 3.0), obstacles=(wall,)),
        robots=tuple(Robot(id=f"r{k}", pose=(0.0, -1.3, 0.0), tail=Tail(length=0.5)) for k in (1, 2)),
        objects=tuple(Object(id=o, pose=(x, y, 0.0), labels=("PINK",)) for o, (x, y) in pts.items()),
        goals=(Goal("g1", (1.0, 0.0)), Goal("g2", (-1.0, 1.0)), Goal("g3", (-1.0, -1.0))),
        task=Task(kind="multi", formula=F3, capacity_single=1, capacity_pair=5))
    open_sc = replace(sc, arena=Arena(size=(3.0, 3.0)))
    assert plan_multi(open_sc, "ons").final_sites["o1"] == "g1"  # without the wall: the cheapest choice
    P = build_problem(sc)
    assert P.blocked[0, P.goal_site(0)]
    plan = plan_multi(sc, "ons")
    where = _replay(plan, sc)
    assert _f3_ok(where) and where["o1"] == "o1" and at(where, "g1") == {"o2", "o3"}
    assert plan.expanded_states <= ons_dive_after(P.n, P.m) + P.n
    assert plan.cost >= plan_multi(sc, "basic", time_limit=120).cost - 1e-9


# -- progress and --time-limit ----------------------------------------------------------------------------
def test_progress_lines_report_expanded_best_and_bound():
    out = io.StringIO()
    prog = Progress(after=0.0, every=0.0, stream=out)
    sc = f3_family(5, 2, seed=0)
    sc = replace(sc, task=replace(sc.task, formula=F3_SMALL))
    plan = plan_multi(sc, "anytime", time_limit=30, progress=prog)
    lines = out.getvalue().splitlines()
    assert lines and all(line.startswith("tailbot: planning ") for line in lines)
    assert any("planning ons:" in line for line in lines)
    ons_lines = [line for line in lines if "planning ons:" in line]
    assert all("best plan none yet" in line for line in ons_lines)
    for line in lines:
        if "planning anytime:" in line:  # branch and bound: ONS's plan is the incumbent
            assert "best plan " in line and "none yet" not in line and ", bound " in line
    assert plan.lower_bound <= plan.cost


def _write_toml(sc, path: Path) -> Path:
    """The instance as a scenario file; robots sharing a start are parked on the free spots nearest it (a
    file may not stack cars, scenario_check; the 3 m family has no room for a depot row)."""
    lines = ["schema = 1", f'name = "{sc.name}"', "[arena]", f"size = [{sc.arena.size[0]}, {sc.arena.size[1]}]"]
    spot = sc.robots[0].pose[:2]
    poses = [r.pose for r in sc.robots]
    if all(r.pose[:2] == spot for r in sc.robots):
        half = sc.arena.size[0] / 2 - 0.15
        grid = sorted(((spot[0] + 0.25 * i, spot[1] + 0.25 * j) for i in range(-8, 9) for j in range(-8, 9)),
                      key=lambda p: math.dist(p, spot))
        free = [p for p in grid if max(abs(p[0]), abs(p[1])) < half
                and all(math.dist(p, o.pose[:2]) > 0.25 for o in sc.objects)]
        poses = [(x, y, 0.0) for x, y in free[:len(sc.robots)]]
    for r, pose in zip(sc.robots, poses, strict=True):
        lines += ["[[robots]]", f'id = "{r.id}"', f"pose = [{pose[0]}, {pose[1]}, {pose[2]}]",
                  f"tail = {{ length = {r.tail.length} }}"]
    for o in sc.objects:
        lines += ["[[objects]]", f'id = "{o.id}"', f"pose = [{o.pose[0]}, {o.pose[1]}, 0.0]", 'labels = ["PINK"]']
    for g in sc.goals:
        lines += ["[[goals]]", f'id = "{g.id}"', f"position = [{g.position[0]}, {g.position[1]}]"]
    lines += ["[task]", 'kind = "multi"', f'formula = "{sc.task.formula}"',
              f"capacity = {{ single = {sc.task.capacity_single}, pair = {sc.task.capacity_pair} }}"]
    path.write_text("\n".join(lines) + "\n")
    return path


def _cli(*args: str, timeout: float = 120) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "groundstation.cli", "plan", "multi", *args],
                         capture_output=True, text=True, timeout=timeout)
    return out, time.perf_counter() - t0


def test_time_limit_stops_exact_and_basic_with_a_reason(tmp_path):
    """20 objects / 6 robots: the optimal searches need far longer than 2 s (one expansion of the
    root enumerates millions of joint steps)."""
    path = _write_toml(f3_family(20, 6, seed=0), tmp_path / "big.toml")
    for algo in ("basic", "exact"):
        out, dt = _cli(str(path), "--algo", algo, "--time-limit", "2")
        assert out.returncode == 1, out.stderr
        last = out.stderr.strip().splitlines()[-1]
        assert "time limit 2 s reached" in last and "no plan yet" in last and "--algo ons/anytime" in last
        assert "planning " + algo + ":" in out.stderr  # progress lines while it ran (> 1 s)
        assert dt < 40  # unbounded, the root expansion alone takes minutes (interpreter start included)


def test_time_limit_makes_anytime_return_its_best_plan_with_a_bound(tmp_path):
    sc = f3_family(20, 6, seed=0)
    path = _write_toml(sc, tmp_path / "big.toml")
    out, dt = _cli(str(path), "--algo", "anytime", "--time-limit", "2", "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["optimal"] is False and 0 < doc["lower_bound"] <= doc["cost"]
    assert doc["planning_time_s"] < 2 + 1.5 and dt < 40
    assert _f3_ok(doc["final_sites"])
    with pytest.raises(SearchLimit, match="time limit"):
        plan_multi(sc, "basic", time_limit=1)

"""Goal formula parser: grammar, clear errors with positions, z3 and Python semantics agree."""

from __future__ import annotations

import itertools

import pytest
import z3

from groundstation.errors import BadInput
from groundstation.mocct.formula import START, parse_formula
from groundstation.mocct.goals import GoalOracle

OBJS = {"o1": ("PINK", "CYLINDER"), "o2": ("PINK",), "o3": ("YELLOW", "CYLINDER"), "o4": ("YELLOW",)}
GOALS = ("g1", "g2")
F = {
    "F1": "forall o. PINK(o) & CYLINDER(o) -> AT(o, g1)",
    "F2": "NUM(g1) = 4 & COUNT(o: PINK(o) & AT(o, g1)) >= 2",
    "F3": "0 < NUM(g2) & NUM(g2) < NUM(g1) & NUM(g1) + NUM(g2) = 3",
    "iff": "forall o. AT(o, g1) <-> PINK(o)",
    "pairs": "forall o, p. o != p & AT(o, g1) & AT(p, g1) -> !(YELLOW(o) & YELLOW(p))",
    "exists": "exists o. YELLOW(o) & AT(o, g2) | NUM(g1) - 1 >= 2",
    "const": "AT(o3, g2) & !AT(o1, g2)",
}


def _reference(name: str, loc: dict[str, int]) -> bool:
    """Hand-written meaning of each formula (independent of the parser)."""
    num = [sum(1 for v in loc.values() if v == g) for g in range(2)]
    pink = {o for o, labs in OBJS.items() if "PINK" in labs}
    yellow = {o for o, labs in OBJS.items() if "YELLOW" in labs}
    cyl = {o for o, labs in OBJS.items() if "CYLINDER" in labs}
    if name == "F1":
        return all(loc[o] == 0 for o in pink & cyl)
    if name == "F2":
        return num[0] == 4 and sum(1 for o in pink if loc[o] == 0) >= 2
    if name == "F3":
        return 0 < num[1] < num[0] and num[0] + num[1] == 3
    if name == "iff":
        return all((loc[o] == 0) == (o in pink) for o in OBJS)
    if name == "pairs":
        return sum(1 for o in yellow if loc[o] == 0) < 2
    if name == "exists":
        return any(loc[o] == 1 for o in yellow) or num[0] - 1 >= 2
    if name == "const":
        return loc["o3"] == 1 and loc["o1"] != 1
    raise KeyError(name)


@pytest.mark.parametrize("name", sorted(F))
def test_python_and_z3_semantics_match_reference(name):
    f = parse_formula(F[name], OBJS, GOALS)
    lv = {o: z3.Int(o) for o in OBJS}
    expr = f.to_z3(lv)
    for vals in itertools.product((START, 0, 1), repeat=len(OBJS)):
        loc = dict(zip(OBJS, vals, strict=True))
        want = _reference(name, loc)
        assert f.holds(loc) == want, (name, loc)
        sub = z3.substitute(expr, *[(lv[o], z3.IntVal(v)) for o, v in loc.items()])
        assert z3.is_true(z3.simplify(sub)) == want, (name, loc)


@pytest.mark.parametrize("text,needle", [
    ("forall o. PINK(o) & -> AT(o, g1)", "column 21"),
    ("forall o PINK(o)", "expected '.'"),
    ("AT(o1, g1", "expected ')'"),
    ("AT(o1, g1) AT(o2, g1)", "missing operator"),
    ("NUM(g1) = 4 $", "unexpected character '$'"),
    ("", "empty"),
    ("forall o. AT(o, g9)", "unknown goal 'g9'"),
    ("forall o. GREEN(o) -> AT(o, g1)", "unknown label 'GREEN'"),
    ("AT(x, g1)", "unknown variable or object 'x'"),
    ("NUM(g1) + 1", "is a number"),
    ("PINK(o1) + 1 = 2", "adds numbers"),
    ("!NUM(g1)", "applies to a condition"),
])
def test_bad_formulas_name_the_problem(text, needle):
    with pytest.raises(BadInput) as exc:
        parse_formula(text, OBJS, GOALS)
    assert needle in str(exc.value)


def test_precedence():
    f = parse_formula("AT(o1, g1) | AT(o2, g1) & AT(o3, g1) -> AT(o4, g1)", OBJS, GOALS)
    # & binds tighter than |, which binds tighter than ->
    loc = {"o1": 0, "o2": START, "o3": START, "o4": START}
    assert not f.holds(loc)
    loc = {"o1": START, "o2": 0, "o3": START, "o4": START}
    assert f.holds(loc)


def test_oracle_detects_unsatisfiable_and_merges():
    f = parse_formula("AT(o1, g1) & AT(o2, g2)", OBJS, GOALS)
    oracle = GoalOracle(f)
    assert oracle.initially_satisfiable()
    merged = frozenset({(("o1", "o2"), "goal"), (("o3",), "start"), (("o4",), "start")})
    assert not oracle.satisfiable(merged)  # bundled objects can never end apart
    assert not GoalOracle(parse_formula("NUM(g1) > 4", OBJS, GOALS)).initially_satisfiable()
    assert not GoalOracle(parse_formula("AT(o1, g1) & AT(o1, g2)", OBJS, GOALS)).initially_satisfiable()
    must = oracle.must_move(frozenset(((o,), "start") for o in OBJS), dict.fromkeys(OBJS, START))
    assert must == {"o1", "o2"}

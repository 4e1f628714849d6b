"""Scenario fuzzing: random mutations of a valid scenario TOML (wrong types, NaN/inf, negative and
huge numbers, unknown keys, deleted or duplicated lines, broken syntax), including a [hil.faults]
table, always end in a valid Scenario + FaultPlan or a one-line BadInput that names where the
problem is, never in another exception."""

from __future__ import annotations

import re

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.errors import BadInput
from groundstation.scenario import parse_scenario, scenario_dir
from hil.faults import plan_from_table

FAULTS = '''
[hil.faults]
link_loss = 0.2
link_corrupt = 0.01
link_outages = [[20.0, 5.0]]
camera_dropout = 0.1
reboots = ["r1@30"]
stalls = ["r1@12:3"]
'''
BASE = (scenario_dir() / "paper_fig3_9.toml").read_text() + FAULTS
LINES = BASE.splitlines()
VALUES = ["nan", "inf", "-inf", "-1", "0", "1e308", "-1e308", '""', '"x"', "true", "[]", "{}", "[1, \"a\"]",
          "{ x = 1 }", "[nan, nan]", "[[1, 2]]", '["r9@1"]', '["r1@-5"]', '["r1@x:1"]', "[[1]]", "2.5",
          "[0.0, 0.0, 0.0, 0.0]", '"r1@nan"', "1979-05-27", "[[nan, 1.0]]", "[[1.0, -1.0]]"]
JUNK = ["= 1", "[", "]]", "x = ", "[[robots]]", "[hil.faults]", "unknown_key = 1", "[nope]\na = 1", "a.b.c = 1",
        "link_loss = 0.5", "\x00", "\"unterminated"]


def _where(msg: str) -> bool:
    """The message locates the problem: file:line, a TOML line/column, or the dotted key."""
    return bool(re.search(r":\d+:|line \d+|\w+(\[\d+\])?\.\w+|^<scenario>: \w+:|--[\w-]+", msg))


@st.composite
def mutated(draw) -> str:
    lines = list(LINES)
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["value", "value", "value", "junk", "delete", "duplicate", "unknown"]))
        assign = [i for i, line in enumerate(lines) if re.match(r"^\s*\w+\s*=", line)] or [0]
        if op == "value":
            i = draw(st.sampled_from(assign))
            key = lines[i].split("=", 1)[0]
            lines[i] = f"{key}= {draw(st.sampled_from(VALUES))}"
        elif op == "junk":
            lines.insert(draw(st.integers(0, len(lines))), draw(st.sampled_from(JUNK)))
        elif op == "delete" and len(lines) > 1:
            del lines[draw(st.integers(0, len(lines) - 1))]
        elif op == "duplicate":
            i = draw(st.sampled_from(assign))
            lines.insert(i, lines[i])
        else:
            i = draw(st.sampled_from(assign))
            lines.insert(i + 1, f"{draw(st.sampled_from(['zzz', 'speed', 'Pose', 'x_y']))} = 1")
    return "\n".join(lines) + "\n"


def test_base_is_valid() -> None:
    sc = parse_scenario(BASE)
    plan = plan_from_table(sc.hil["faults"]).check_cars(r.id for r in sc.robots)
    assert plan.link_loss == 0.2 and plan.reboots[0].car == "r1" and plan.stalls[0].duration == 3.0


@settings(max_examples=600, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_scenarios_fail_only_with_bad_input(text: str) -> None:
    try:
        sc = parse_scenario(text)
        plan_from_table((sc.hil or {}).get("faults")).check_cars(r.id for r in sc.robots)
    except BadInput as exc:
        msg = str(exc)
        assert msg and "\n" not in msg.strip(), f"multi-line error: {msg!r}"
        assert _where(msg), f"error does not say where: {msg!r}"

"""α per Kim 2017 §3.5.2.3: two degrees of freedom, α3 = 1 − α1 − α2; a vector that does not sum to 1 is refused."""

from __future__ import annotations

import pytest

from groundstation.errors import BadInput
from groundstation.scenario import Preferences, complete_preferences, load_scenario, parse_scenario
from groundstation.task_setup import parse_preferences, with_planner


@pytest.mark.parametrize(("given", "want"), [
    ({"time": 0.0003, "safety": 0.1}, (0.0003, 0.8997, 0.1)),          # §3.5.3 Path-1: α2 = 1 − α1 − α3
    ({"time": 1e-5, "safety": 0.0}, (1e-5, 1 - 1e-5, 0.0)),             # Figure 3.9: α3 = 0
    ({"accuracy": 0.6, "safety": 0.4}, (0.0, 0.6, 0.4)),
    ({"time": 0.0003, "accuracy": 0.5997, "safety": 0.4}, (0.0003, 0.5997, 0.4)),
    ({"time": 0.2, "accuracy": 0.3, "safety": 0.5 + 5e-7}, (0.2, 0.3, 0.5 + 5e-7)),   # within ±1e-6
])
def test_two_fix_the_third(given: dict, want: tuple) -> None:
    p = complete_preferences(given)
    assert (p.time, p.accuracy, p.safety) == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize(("given", "words"), [
    ({"time": 0.0003, "accuracy": 1.0, "safety": 0.1}, "normalised vector time=0.000272653, accuracy=0.908843, "
                                                        "safety=0.0908843"),
    ({"time": 0.0003}, "give two of"),
    ({}, "give two of"),
    ({"time": 0.7, "safety": 0.6}, "leaves no room for accuracy"),
    ({"time": -1, "safety": 0.1}, "time must be a finite number >= 0"),
    ({"speed": 1, "safety": 0.1}, "unknown preference 'speed'"),
])
def test_bad_vectors_are_refused(given: dict, words: str) -> None:
    with pytest.raises(BadInput, match=words.replace("(", r"\(").replace("+", r"\+")):
        complete_preferences(given)


def test_scenario_table_is_completed_and_checked() -> None:
    base = load_scenario("paper_fig3_9")
    assert base.planner.preferences == Preferences(0.0002, 1 - 0.0002, 0.0)
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "hil/scenarios/paper_fig3_9.toml").read_text()
    bad = text.replace("preferences = { time = 0.0002, safety = 0.0 }",
                       "preferences = { time = 0.0002, accuracy = 1.0, safety = 0.0 }")
    assert bad != text
    with pytest.raises(BadInput, match=r"planner\.preferences: .*must be 1.*accuracy=0\.9998"):
        parse_scenario(bad)


def test_override_replaces_the_whole_vector() -> None:
    sc = with_planner(load_scenario("paper_obstacle"), preferences=parse_preferences("time=0.0001,safety=0.1"))
    assert sc.planner.preferences == Preferences(0.0001, pytest.approx(0.8999), 0.1)


@pytest.mark.parametrize(("value", "words"), [
    ("time=0.0003,accuracy=1,safety=0.1", "normalised vector"),
    ("time=0.0003", "give two of"),
])
def test_cli_exits_2_with_the_reason(value: str, words: str, capsys: pytest.CaptureFixture[str]) -> None:
    from groundstation.cli import main

    assert main(["plan", "single", "paper_fig3_9", "--preferences", value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err

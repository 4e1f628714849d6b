"""`tailbot sim` bad input: exit 2 with a one-line reason, before anything is simulated."""

from __future__ import annotations

import pytest

from groundstation.cli import main
from groundstation.scenario import scenario_dir


def _scenario_with_goal(tmp_path, goal):
    text = (scenario_dir() / "paper_fig3_9.toml").read_text().replace("position = [1.00, -1.00]", f"position = {goal}")
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("argv_tail, words", [
    (["no_such_scenario"], "not found"),
    (["--max-time", "-3"], "--max-time"),
    (["--link-loss", "1.5"], "link"),
])
def test_bad_arguments(capsys, tmp_path, argv_tail, words):
    rc = main(["sim", *argv_tail, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and words in err and "\n" not in err


def test_goal_outside_the_arena(capsys, tmp_path):
    rc = main(["sim", str(_scenario_with_goal(tmp_path, "[9.0, -1.0]")), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "outside the arena" in err and ":" in err and "\n" not in err

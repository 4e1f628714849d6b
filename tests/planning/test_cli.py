"""`tailbot plan single`: JSON output, plot, and exit code 2 with a one-line reason on bad input."""

from __future__ import annotations

import json

import pytest

from groundstation.cli import main

BASE = """
schema = 1
name = "t"
[arena]
size = [5.18, 4.27]
{obstacles}
[[robots]]
id = "r1"
pose = [-1.60, 1.00, 0.0]
[[objects]]
id = "o1"
pose = {object_pose}
[[goals]]
id = "g1"
position = {goal}
radius = {radius}
[task]
kind = "single"
[planner]
primitives = {prims}
nodes = 3000
particles = 20
"""


def _write(tmp_path, **kw):
    vals = dict(obstacles="", object_pose="[-1.0, 1.0, 0.0]", goal="[1.0, -1.0]", radius="0.30",
                prims='["U0", "U1", "U2"]')
    vals.update(kw)
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(**vals))
    return str(p)


def test_json_and_plot(tmp_path, capsys):
    png = tmp_path / "plan.png"
    rc = main(["plan", "single", _write(tmp_path), "--json", "--seed", "3", "--nodes", "4000", "--plot", str(png)])
    out = capsys.readouterr()
    assert rc == 0, out.err
    doc = json.loads(out.out)
    assert doc["tree_nodes"] == 4000
    assert doc["primitives"] and all({"name", "phi"} <= set(p) for p in doc["primitives"])
    assert len(doc["predicted_final"]) == 3
    assert set(doc["costs"]) >= {"time", "accuracy", "safety", "total"}
    assert doc["planning_time_s"] > 0
    assert png.stat().st_size > 10000 and png.read_bytes()[:4] == b"\x89PNG"


def test_same_seed_same_plan(tmp_path, capsys):
    path = _write(tmp_path)
    outs = []
    for _ in range(2):
        assert main(["plan", "single", path, "--json", "--seed", "9"]) == 0
        d = json.loads(capsys.readouterr().out)
        outs.append([(p["name"], round(p["phi"], 9)) for p in d["primitives"]])
    assert outs[0] == outs[1]


@pytest.mark.parametrize("kw, needle", [
    # 3.5 cm from both walls: an object touching them (a strike can slide it there, walls.py) stops 5.6 cm off
    (dict(goal="[2.55, -2.1]", radius="0.05"), "goal"),
    (dict(obstacles="obstacles = [ { polygon = [[0.5, -1.5], [1.5, -1.5], [1.5, -0.5], [0.5, -0.5]] } ]"),
     "goal"),
    (dict(obstacles="obstacles = [ { polygon = [[-1.3, 0.7], [-0.7, 0.7], [-0.7, 1.3], [-1.3, 1.3]] } ]"),
     "obstacle"),
    (dict(prims='["U0", "U9"]'), "U9"),
    (dict(object_pose="[nan, 1.0, 0.0]"), "finite"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, kw, needle):
    rc = main(["plan", "single", _write(tmp_path, **kw), "--json"])
    err = capsys.readouterr().err
    assert rc == 2
    lines = [ln for ln in err.splitlines() if ln.startswith("tailbot: error:")]
    assert len(lines) == 1 and needle in lines[0], err


def test_unreachable_goal_in_a_walled_off_corner(tmp_path, capsys):
    wall = ("obstacles = [ { polygon = [[0.2, -2.2], [0.4, -2.2], [0.4, -0.2], [0.2, -0.2]] }, "
            "{ polygon = [[0.2, -0.4], [2.7, -0.4], [2.7, -0.2], [0.2, -0.2]] } ]")
    rc = main(["plan", "single", _write(tmp_path, obstacles=wall), "--json", "--nodes", "3000"])
    err = capsys.readouterr().err
    assert rc == 2 and "unreachable" in err and "nodes" in err

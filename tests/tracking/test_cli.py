"""`tailbot track` end to end on a rendered image folder (CONTRACTS.md JSON lines)."""

from __future__ import annotations

import json
import math

import pytest

from groundstation.cli import main
from hil.camera import FolderWriter, VirtualCamera, grid_scenario

SCENARIO = """schema = 1
[arena]
size = [5.0, 5.0]
[camera]
calibration = "cam.yaml"
height = 3.0
resolution = [1920, 1080]
{markers}
[[robots]]
id = "r1"
pose = [0.0, 0.0, 0.0]
tag = {{ id = 20, size = 0.10, height = 0.12 }}
[[objects]]
id = "o1"
pose = [1.0, 0.0, 0.0]
tag = {{ id = 40, size = 0.10, height = 0.05 }}
[[goals]]
id = "g1"
position = [1.0, 1.0]
"""


def truth(k):
    return {"r1": (-1.0 + 0.01 * k, 0.5, 0.2 * k), "o1": (1.0, -0.5, 1.0)}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("track")
    base = grid_scenario(1, 1, arena=(5.0, 5.0))
    markers = "\n".join(f"[[markers]]\nid = {m.id}\nposition = [{m.position[0]}, {m.position[1]}]\nsize = 0.10"
                        for m in base.markers)
    (d / "s.toml").write_text(SCENARIO.format(markers=markers))
    from groundstation.scenario import load_scenario

    sc = load_scenario(d / "s.toml")
    cam = VirtualCamera(sc, seed=4, dist=[-0.06, 0.01, 0, 0, 0])
    cam.write_calibration(d / "cam.yaml")
    with FolderWriter(d / "frames") as w:
        for k in range(6):
            w.write(cam.render(truth(k)), 0.04 * k)
    return d


def test_track_json_lines(recorded, capsys):
    rc = main(["track", "--source", str(recorded / "frames"), "--scenario", str(recorded / "s.toml"), "--json",
               "--annotate", str(recorded / "last.png")])
    assert rc == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [x["frame"] for x in lines] == list(range(6))
    assert lines[3]["t"] == pytest.approx(0.12)
    for k, doc in enumerate(lines):
        for eid, p in truth(k).items():
            x, y, th = doc["entities"][eid]
            assert math.hypot(x - p[0], y - p[1]) < 0.01
            assert abs(math.remainder(th - p[2], 2 * math.pi)) < math.radians(1)
    assert (recorded / "last.png").stat().st_size > 1000


def test_track_apriltag_backend_text_output(recorded, capsys):
    rc = main(["track", "--source", str(recorded / "frames"), "--scenario", str(recorded / "s.toml"),
               "--backend", "apriltag", "--max-frames", "2"])
    assert rc == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 2 and "r1=(" in out[0]


def test_track_errors(recorded, capsys):
    # a missing --source path is bad input (exit 2), caught when the arguments are parsed
    assert main(["track", "--source", str(recorded / "nothing"), "--scenario", str(recorded / "s.toml")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["track", "--source", str(recorded / "frames"), "--scenario", "no_such_scenario"]) == 2
    assert main(["track", "--source", str(recorded / "frames"), "--scenario", str(recorded / "s.toml"),
                 "--calibration", str(recorded / "missing.yaml")]) == 2

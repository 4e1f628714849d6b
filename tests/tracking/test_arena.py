"""`tailbot calibrate arena`: per-marker residuals, a moved marker is caught, unlisted tags located."""

from __future__ import annotations

import dataclasses
import json

import pytest

from calibration.arena import survey_arena
from groundstation.cli import main
from groundstation.errors import BadInput
from hil.camera import FolderWriter


def _toml(scene, calib, marker1=None, extra_marker=False):
    m = [(mk.id, mk.position) for mk in scene.markers]
    if marker1 is not None:
        m[1] = (1, marker1)
    lines = ["schema = 1", "[arena]", "size = [5.0, 5.0]", "[camera]", f'calibration = "{calib}"',
             "height = 3.0", "resolution = [1920, 1080]"]
    for i, p in m:
        lines += ["[[markers]]", f"id = {i}", f"position = [{p[0]}, {p[1]}]", "size = 0.10"]
    lines += ["[[objects]]", 'id = "o1"', "pose = [0.0, 0.0, 0.0]", "tag = { id = 40, size = 0.10, height = 0.05 }",
              "[[goals]]", 'id = "g1"', "position = [1.0, 1.0]"]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def frames(scene_1080, camera_1080):
    return [camera_1080.render({}) for _ in range(3)]


def test_survey_residuals_small(scene_1080, camera_1080, frames):
    s = survey_arena(frames, scene_1080, camera_1080.intrinsics)
    assert all(m.seen for m in s.markers)
    assert s.worst_residual < 0.005
    assert s.rms_px < 0.3
    assert abs(s.camera_position[2] - 3.0) < 0.01
    assert 0.5 < s.camera_tilt_deg < 1.0          # the rendered camera is tilted by (0.012, -0.008) rad


def test_moved_marker_and_unlisted_tag(tmp_path, scene_1080, camera_1080, frames, capsys):
    camera_1080.write_calibration(tmp_path / "cam.yaml")
    with FolderWriter(tmp_path / "frames") as w:
        for k, f in enumerate(frames):
            w.write(f, k / 30)
    good = tmp_path / "good.toml"
    good.write_text(_toml(scene_1080, "cam.yaml"))
    assert main(["calibrate", "arena", "--source", str(tmp_path / "frames"), "--scenario", str(good), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] and doc["worst_residual_m"] < 0.005
    moved = tmp_path / "moved.toml"
    p1 = scene_1080.markers[1].position
    moved.write_text(_toml(scene_1080, "cam.yaml", marker1=(p1[0] - 0.05, p1[1])))
    assert main(["calibrate", "arena", "--source", str(tmp_path / "frames"), "--scenario", str(moved),
                 "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert not doc["ok"]
    assert doc["markers"]["1"]["residual_m"] == pytest.approx(0.05, abs=0.01)
    assert doc["suspect"] == 1


def test_unlisted_tag_located(scene_1080, camera_1080):
    three = dataclasses.replace(scene_1080, markers=scene_1080.markers[:3])
    s = survey_arena([camera_1080.render({})], three, camera_1080.intrinsics)
    x, y, _, side = s.unknown[3]
    ex, ey = scene_1080.markers[3].position
    assert abs(x - ex) < 0.01 and abs(y - ey) < 0.01 and abs(side - 0.10) < 0.003


def test_needs_two_markers(scene_1080, camera_1080):
    one = dataclasses.replace(scene_1080, markers=scene_1080.markers[:1])
    with pytest.raises(BadInput, match="fewer than 2"):
        survey_arena([camera_1080.render({})], one, camera_1080.intrinsics)

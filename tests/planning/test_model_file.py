"""One model-file reader: the planner and calibration read a file the same way and fail on it the same way."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from groundstation.errors import BadInput
from groundstation.planning.model_file import models_dir, read_model_file, resolve_model
from groundstation.planning.models import load_model

ROOT = Path(__file__).resolve().parents[2]


def _paper() -> dict:
    return json.loads((models_dir() / "paper.json").read_text())


def _tailbot(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "groundstation.cli", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=300)


def test_same_file_gives_the_same_model_through_both_entry_points(tmp_path):
    doc = _paper()
    doc["primitives"]["U1"]["mean"] = [30.0, -4.0, 5.5]
    doc["primitives"]["HOOK_TOW"] = {"kind": "table", "motion": "hook_tow", "wind_turns": 1, "tow_cm": 40,
                                     "samples_table": [[48, 1, 0.4], [50, -0.5, 0.35], [47, 0.2, 0.5]]}
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(doc))
    planner, calib = load_model(str(path)), read_model_file(str(path))
    assert set(planner.primitives) == set(calib.primitives)
    si = np.array([0.01, 0.01, -1.0])                 # cm -> m, "cw" theta -> counter-clockwise positive
    u1p, u1c = planner.primitive("U1"), calib.primitives["U1"]
    assert np.allclose(u1p.mean, u1c.displacement.mean * si)
    assert np.allclose(u1p.cov, u1c.displacement.cov * np.outer(si, si))
    cm = np.array([0.01, 0.01, 1.0])                  # the robot's end pose is not mirrored
    assert np.allclose(u1p.robot_end_cov, u1c.robot_end.cov * np.outer(cm, cm))
    assert np.allclose(planner.primitive("HOOK_TOW").table, calib.primitives["HOOK_TOW"].table * si)
    u0 = planner.primitive("U0")
    assert u0.d_range[1] == pytest.approx((planner.tail_length - calib.primitives["U0"].l_min * 0.01) / 2)
    # a shipped name and its path are the same file for both
    assert resolve_model("paper") == resolve_model(models_dir() / "paper.json") == models_dir() / "paper.json"
    assert load_model("paper").primitive("U1").mean.tolist() == load_model(str(models_dir() / "paper.json")) \
        .primitive("U1").mean.tolist()


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d["primitives"]["U1"]["cov"][0].__setitem__(1, 9.0), "primitives.U1.cov: is not symmetric"),
    (lambda d: d["primitives"]["U1"].__setitem__("kind", "magic"), "primitives.U1.kind: is 'magic'"),
    (lambda d: d["primitives"]["U2"].pop("mean"), "primitives.U2.mean: missing"),
    (lambda d: d["primitives"]["U1"].__setitem__("samples", 0), "primitives.U1.samples: is 0"),
])
def test_a_bad_file_gives_the_same_error_from_both(tmp_path, mutate, key):
    doc = _paper()
    mutate(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    errors = []
    for read in (load_model, read_model_file):
        with pytest.raises(BadInput) as ei:
            read(str(path))
        errors.append(str(ei.value))
    assert errors[0] == errors[1]
    assert errors[0].startswith(f"{path}: {key}")


def test_cli_sim_and_calibrate_report_the_same_bad_file_error(tmp_path):
    """`--model FILE` on `tailbot sim` (the planner's reader) and `tailbot calibrate primitives` (calibration's)."""
    doc = _paper()
    doc["primitives"]["U1"]["cov"][0][1] = 9.0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    sim = _tailbot("sim", "--no-camera", "--model", str(bad), "--out", str(tmp_path / "run"), cwd=tmp_path)
    cal = _tailbot("calibrate", "primitives", "--primitive", "U1", "--executor", "model", "--model", str(bad), "--runs", "2",
                   "--out", str(tmp_path / "out.json"), cwd=tmp_path)
    want = f"{bad}: primitives.U1.cov: is not symmetric"
    assert sim.returncode == cal.returncode == 2, (sim.stderr, cal.stderr)
    assert want in sim.stderr and want in cal.stderr
    assert not (tmp_path / "out.json").exists()

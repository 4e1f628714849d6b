"""HIL calibration (world executor: the firmware's executor in-process on hil.world physics).

1. Round trip of the rotation convention: calibrate -> model file -> the planner's loader predicts
   the rotation that was measured, sign included (a clockwise turn comes back negative).
2. A short campaign's fitted mean agrees with a longer reference campaign (other seeds) within the
   statistical tolerance.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from calibration.fit import RunRecord, fit_primitive
from calibration.primitives_cli import register
from calibration.runner import EXECUTORS, ExecutorOptions, run_campaign, run_file_for

pytest.importorskip("hil.world")


def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


def _records(path) -> list[RunRecord]:
    lines = path.read_text().splitlines()[1:]
    return [RunRecord.from_json(json.loads(x)) for x in lines]


@pytest.mark.parametrize("prim", ["U1", "U2"])
def test_calibrated_model_roundtrips_through_the_planner(tmp_path, capsys, prim):
    from groundstation.planning.models import load_model as load_planner_model

    out = tmp_path / "hil.json"
    assert _cli(["primitives", "--primitive", prim, "--runs", "3", "--sim", "--executor", "world",
                 "--out", str(out), "--jobs", "1", "--json"]) == 0
    capsys.readouterr()
    recs = [r for r in _records(run_file_for(out, prim, 1)) if r.ok]
    assert len(recs) == 3
    measured = np.array([r.displacement for r in recs]).mean(axis=0)      # cm, cm, rad (ccw +, continuous)
    p = load_planner_model(out).primitive(prim)
    predicted = p.nominal(np.zeros(1))[0]                                 # m, m, rad in the planner's frame
    assert predicted[0] * 100 == pytest.approx(measured[0], abs=1e-3)
    assert predicted[1] * 100 == pytest.approx(measured[1], abs=1e-3)
    assert predicted[2] == pytest.approx(measured[2], abs=1e-4)           # same turn, same sign
    if prim == "U1":
        assert predicted[2] < -np.pi                                      # U1 winds the object > half a turn cw
    # the planner's sampled displacements are centred on the measurement too
    s = p.sample(np.random.default_rng(0), np.zeros(1), 4000)[0]
    sd = np.sqrt(np.diag(p.cov))
    assert np.all(np.abs(s.mean(axis=0) - predicted) <= 5 * sd / np.sqrt(4000) + 1e-9)


def test_short_campaign_within_tolerance_of_reference(tmp_path):
    ex = EXECUTORS["world"](ExecutorOptions("U1"))
    ref = run_campaign(ex, 16, tmp_path / "ref.jsonl", primitive="U1", base_seed=101, executor_name="world",
                       jobs=2)
    short = run_campaign(ex, 5, tmp_path / "short.jsonl", primitive="U1", base_seed=7, executor_name="world",
                         jobs=2)
    fr, fs = fit_primitive("U1", ref.records), fit_primitive("U1", short.records)
    assert fr.used == 16 and fs.used == 5
    mr, ms = fr.model.displacement.mean, fs.model.displacement.mean
    sd = np.sqrt(np.diag(fr.model.displacement.cov))
    tol = 4.0 * sd * np.sqrt(1 / 5 + 1 / 16) + np.array([0.05, 0.05, 0.005])   # 4 sigma of the difference
    assert np.all(np.abs(ms - mr) <= tol), (ms, mr, tol)
    assert mr[0] > 10 and mr[2] > np.pi                                        # dragged forward, wound cw


def test_shape_and_mass_choose_the_simulated_object(tmp_path, capsys):
    from groundstation.errors import BadInput

    out = tmp_path / "tri.json"
    base = ["primitives", "--primitive", "U1", "--runs", "2", "--sim", "--executor", "world", "--out", str(out),
            "--jobs", "1", "--json"]
    with pytest.raises(BadInput, match="--shape 'blob' is unknown"):
        _cli(base + ["--shape", "blob"])
    with pytest.raises(BadInput, match="--mass -1.0 must be a positive"):
        _cli(base + ["--mass", "-1"])
    with pytest.raises(BadInput, match="add --sim"):
        _cli(["primitives", "--primitive", "U1", "--executor", "model", "--shape", "star", "--out", str(out)])
    with pytest.raises(BadInput, match="add --sim"):
        _cli(["primitives", "--primitive", "U1", "--executor", "model", "--mu", "0.2", "--out", str(out)])
    for bad in ("0", "nan", "3"):
        with pytest.raises(BadInput, match="--mu .* must be a floor friction coefficient"):
            _cli(base + ["--mu", bad])
    assert _cli(base + ["--shape", "triangle", "--mass", "23"]) == 0
    tri = json.loads(capsys.readouterr().out)
    header = json.loads(run_file_for(out, "U1", 1).read_text().splitlines()[0])["header"]
    assert header["object"] == {"shape": "triangle", "mass_g": 23.0}
    with pytest.raises(BadInput, match="recorded with object="):
        _cli(base + ["--shape", "square", "--mass", "23"])    # resuming with another object is refused
    assert _cli(base + ["--out", str(tmp_path / "cyl.json")]) == 0
    cyl = json.loads(capsys.readouterr().out)
    assert abs(tri["mean"][2] - cyl["mean"][2]) > 0.5        # a triangle winds differently from a cylinder
    assert _cli(base + ["--out", str(tmp_path / "slippery.json"), "--mu", "0.17"]) == 0
    slippery = json.loads(capsys.readouterr().out)
    header = json.loads(run_file_for(tmp_path / "slippery.json", "U1", 1).read_text().splitlines()[0])["header"]
    assert header["object"] == {"mu": 0.17}
    assert slippery["mean"][0] > cyl["mean"][0] + 5           # a slippery object is dragged further

"""Model drift: Bhattacharyya distance is 0 for identical models and grows with a mean shift."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from calibration.compare import bhattacharyya, compare_models, kl, register
from calibration.model_merge import save_model
from groundstation.planning.model_file import Gaussian
from groundstation.planning.model_file import read_model_file as load_model

COV = np.array([[5.1673, 1.6611, 0.2215], [1.6611, 1.4337, 0.1414], [0.2215, 0.1414, 0.0183]])


def test_identical_is_zero_and_grows_with_shift():
    a = Gaussian(np.array([26.9, 5.23, 4.899]), COV, 20)
    assert bhattacharyya(a, a) == pytest.approx(0, abs=1e-12)
    assert kl(a, a) == pytest.approx(0, abs=1e-12)
    ds = [bhattacharyya(a, Gaussian(a.mean + [s, 0, 0], COV)) for s in (0.5, 1, 2, 4)]
    assert all(x < y for x, y in zip(ds, ds[1:], strict=False))
    # equal covariances: D_B = d^T S^-1 d / 8 exactly
    d = np.array([1.0, 0.5, 0.02])
    assert bhattacharyya(a, Gaussian(a.mean + d, COV)) == pytest.approx(d @ np.linalg.solve(COV, d) / 8)
    # 1-D check of the covariance term: N(0,1) vs N(0,4): 0.5 ln((1+4)/2 / sqrt(1*4)) = 0.5 ln 1.25
    g1, g4 = Gaussian(np.zeros(3), np.diag([1.0, 1, 1])), Gaussian(np.zeros(3), np.diag([4.0, 1, 1]))
    assert bhattacharyya(g1, g4) == pytest.approx(0.5 * np.log(1.25))
    assert kl(g1, g4) == pytest.approx(0.5 * (1 / 4 - 1 + np.log(4)))


def test_angles_wrap_and_singular_covariances():
    a = Gaussian(np.array([0, 0, 6.25]), np.diag([1, 1, 0.01]))
    b = Gaussian(np.array([0, 0, 0.02]), np.diag([1, 1, 0.01]))
    d = 0.02 + 2 * np.pi - 6.25                                 # 6.25 and 0.02 rad are 0.053 apart, not 6.23
    assert bhattacharyya(a, b, wrap=True) == pytest.approx(d**2 / 0.01 / 8)       # headings wrap
    assert bhattacharyya(a, b) == pytest.approx(6.23**2 / 0.01 / 8)               # rotations do not
    s2 = np.diag([3, 0.1, 0.0])                                 # the dissertation's Sigma_2
    r = Gaussian(np.array([60, 0, 0]), s2)
    assert bhattacharyya(r, r) == 0
    assert bhattacharyya(r, Gaussian(np.array([61, 0, 0]), s2)) == pytest.approx(1 / 3 / 8)
    assert bhattacharyya(r, Gaussian(np.array([60, 0, 0.1]), s2)) == float("inf")


def test_compare_files_and_cli(tmp_path, capsys):
    m = load_model("paper")
    pa = save_model(m, tmp_path / "a.json")
    doc = json.loads(pa.read_text())
    doc["primitives"]["U1"]["mean"][0] += 2.0
    del doc["primitives"]["U2"]
    pb = tmp_path / "b.json"
    pb.write_text(json.dumps(doc))
    same = compare_models(str(pa), str(pa))
    assert same["primitives"]["U1"]["displacement"]["bhattacharyya"] == 0
    res = compare_models(str(pa), str(pb))
    assert res["primitives"]["U1"]["displacement"]["bhattacharyya"] > 0.05
    assert res["primitives"]["U1"]["robot_end"]["bhattacharyya"] == 0
    assert res["only_in_a"] == ["U2"]
    assert res["primitives"]["HOOK_TOW"]["displacement"]["bhattacharyya"] == 0     # table: fitted from its rows
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["compare", str(pa), str(pb), "--json"])
    assert args.func(args) == 0
    assert json.loads(capsys.readouterr().out)["primitives"]["U1"]["displacement"]["mean_diff"][0] == pytest.approx(2)
    args = parser.parse_args(["compare", str(pa), str(pb)])
    assert args.func(args) == 0
    assert "Bhattacharyya" in capsys.readouterr().out

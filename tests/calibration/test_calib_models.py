"""Model files (read by groundstation/planning/model_file.py, written and merged by calibration/model_merge.py):
validation errors name file, primitive, key and fix; merge pools statistics exactly."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from calibration.model_merge import merge_models, model_to_dict, pool, save_model
from groundstation.errors import BadInput
from groundstation.planning.model_file import Gaussian, ModelFile
from groundstation.planning.model_file import parse_model_file as parse_model
from groundstation.planning.model_file import read_model_file as load_model

DOC = {
    "schema": 1, "source": "Kim 2017, §3.3.4", "created": "2026-12-13",
    "primitives": {
        "U0": {"kind": "analytic", "model": "pulley", "L_min_cm": 20.0, "L_min_var_cm2": 4.0, "samples": 10,
               "noise_cov": [[0.25, 0, 0], [0, 0.25, 0], [0, 0, 0.0025]]},
        "U1": {"kind": "gaussian", "units": ["cm", "cm", "rad"], "mean": [26.9, 5.23, 4.899],
               "cov": [[5.1673, 1.6611, 0.2215], [1.6611, 1.4337, 0.1414], [0.2215, 0.1414, 0.0183]],
               "robot_end": {"mean": [0, 0, 0], "cov": [[3, 0, 0], [0, 0.1, 0], [0, 0, 0]]},
               "samples": 20, "speed": 0.4},
    },
}


def _bad(mutate, match: str) -> None:
    doc = copy.deepcopy(DOC)
    mutate(doc)
    with pytest.raises(BadInput, match=match) as ei:
        parse_model(doc, "lab.json")
    assert "lab.json" in str(ei.value)


def test_valid_roundtrip(tmp_path):
    m = parse_model(DOC, "paper")
    assert m.primitives["U1"].displacement.mean[2] == pytest.approx(4.899)
    assert m.primitives["U1"].extra == {"speed": 0.4}          # unknown keys survive
    assert m.primitives["U0"].l_min == 20.0
    p = save_model(m, tmp_path / "m.json")
    again = load_model(p)
    assert np.allclose(again.primitives["U1"].displacement.cov, m.primitives["U1"].displacement.cov)
    assert model_to_dict(again)["primitives"]["U1"]["speed"] == 0.4


def _set(path, value):
    def f(doc):
        node = doc
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    return f


@pytest.mark.parametrize("path,value,match", [
    (("schema",), 2, "schema"),
    (("primitives",), {}, "primitives"),
    (("primitives", "U1", "kind"), "neural", r"primitives\.U1\.kind: .*analytic, gaussian, table"),
    (("primitives", "U1", "mean"), [1, 2], r"primitives\.U1\.mean: .*shape"),
    (("primitives", "U1", "mean"), [1, float("nan"), 2], r"primitives\.U1\.mean: .*NaN"),
    (("primitives", "U1", "cov"), [[1, 0], [0, 1]], r"primitives\.U1\.cov: .*shape.*3x3"),
    (("primitives", "U1", "cov"), [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]],
     r"primitives\.U1\.cov: .*not symmetric.*positive semi-definite"),
    (("primitives", "U1", "cov"), [[1, 2, 0], [2, 1, 0], [0, 0, 1]], r"primitives\.U1\.cov: .*not positive semi-definite"),
    (("primitives", "U1", "cov"), [[1, 0, 0], [0, float("inf"), 0], [0, 0, 1]], r"U1\.cov: .*NaN or infinity"),
    (("primitives", "U1", "robot_end", "cov"), [[3, 0, 0], [0, -0.1, 0], [0, 0, 0]], r"U1\.robot_end\.cov"),
    (("primitives", "U1", "samples"), 0, r"U1\.samples: "),
    (("primitives", "U0", "L_min_cm"), -3, r"U0\.L_min_cm: .*> 0"),
    (("primitives", "U0", "noise_cov"), [[0.25, 0, 0], [0, -1, 0], [0, 0, 0]],
     r"U0\.noise_cov: .*positive semi-definite"),
    (("primitives", "U1", "units"), ["cm", "cm"], r"U1\.units: "),
])
def test_bad_inputs(path, value, match):
    _bad(_set(path, value), match)


def test_gaussian_needs_mean_and_cov():
    _bad(lambda d: d["primitives"]["U1"].pop("cov"), r"U1\.cov: missing; .*needs both 'mean'.*'cov'")


def test_load_errors(tmp_path):
    f = tmp_path / "broken.json"
    f.write_text("{not json")
    with pytest.raises(BadInput, match="broken.json.*not valid JSON"):
        load_model(f)
    with pytest.raises(BadInput, match="missing.json' not found: give a model JSON path or a name"):
        load_model(tmp_path / "missing.json")


def test_pool_equals_union_statistics():
    rng = np.random.default_rng(3)
    xa = rng.normal(size=(13, 3)) * [2, 1, 0.1] + [10, 0, 1]
    xb = rng.normal(size=(29, 3)) * [1, 3, 0.2] + [12, 1, 1.2]
    g = pool(Gaussian(xa.mean(0), np.cov(xa.T), 13), Gaussian(xb.mean(0), np.cov(xb.T), 29))
    both = np.vstack([xa, xb])
    assert g.samples == 42
    assert np.allclose(g.mean, both.mean(0))
    assert np.allclose(g.cov, np.cov(both.T))


def test_pool_wraps_headings_not_rotations():
    a = Gaussian(np.array([0, 0, 6.2]), np.eye(3) * 0.01, 10)
    b = Gaussian(np.array([0, 0, 0.1]), np.eye(3) * 0.01, 10)
    plain = pool(a, b)                                   # continuous rotations: a turn more is a real difference
    assert plain.mean[2] == pytest.approx(3.15) and plain.cov[2, 2] > 5
    g = pool(a, b, wrap=True)                            # headings (the robot's end pose)
    # mean of 6.2 and 0.1+2pi = 6.3416 -> ~6.2708 (keeps a's branch), not ~3.15
    assert g.mean[2] == pytest.approx((6.2 + 0.1 + 2 * np.pi) / 2)
    assert g.cov[2, 2] < 0.05


def test_merge_pool_and_replace_keep_provenance():
    a = parse_model(DOC, "a")
    doc_b = copy.deepcopy(DOC)
    doc_b["source"] = "lab 2026-12"
    doc_b["primitives"]["U1"]["mean"] = [30.0, 5.0, 4.9]
    doc_b["primitives"]["U2"] = {"kind": "gaussian", "mean": [80, -4.57, 4.51],
                                 "cov": [[122, 5.6, 0], [5.6, 6.99, 0.902], [0, 0.902, 0.4183]], "samples": 20}
    b = parse_model(doc_b, "b")
    pooled = merge_models(a, b, "pool")
    u1 = pooled.primitives["U1"]
    assert u1.samples == 40
    assert u1.displacement.mean[0] == pytest.approx((26.9 + 30.0) / 2)
    assert u1.displacement.cov[0, 0] > 5.1673                  # the mean shift adds spread
    assert [h["source"] for h in u1.history] == ["Kim 2017, §3.3.4", "lab 2026-12"]
    assert pooled.primitives["U0"].l_min == pytest.approx(20.0)
    assert pooled.primitives["U0"].l_min_var == pytest.approx(4.0 * 18 / 19)
    assert pooled.primitives["U0"].noise.cov[0, 0] == pytest.approx(0.25 * 18 / 19)
    assert "U2" in pooled.primitives
    repl = merge_models(a, b, "replace")
    assert repl.primitives["U1"].displacement.mean[0] == 30.0
    assert repl.primitives["U1"].samples == 20
    assert len(repl.primitives["U1"].history) == 2
    # the merged file validates and survives a write/read cycle
    assert parse_model(json.loads(json.dumps(model_to_dict(pooled))), "merged").primitives.keys() == {"U0", "U1", "U2"}


def test_pool_without_counts_is_refused():
    doc_b = copy.deepcopy(DOC)
    del doc_b["primitives"]["U1"]["samples"]
    with pytest.raises(BadInput, match="samples"):
        merge_models(parse_model(DOC, "a"), parse_model(doc_b, "b"), "pool")


def test_table_kind():
    doc = {"schema": 1, "primitives": {"HOOK_TOW": {"kind": "table", "samples_table": [[48, 1, 0.4], [50, -0.5, 0.35]]}}}
    m = parse_model(doc, "t")
    assert m.primitives["HOOK_TOW"].table.shape == (2, 3) and m.primitives["HOOK_TOW"].samples == 2
    merged = merge_models(m, m, "pool")
    assert merged.primitives["HOOK_TOW"].table.shape == (4, 3) and merged.primitives["HOOK_TOW"].samples == 4
    for bad, match in (([], "non-empty"), ([[1, 2]], "samples_table"), ([[1, 2, float("nan")]], "NaN")):
        doc["primitives"]["HOOK_TOW"]["samples_table"] = bad
        with pytest.raises(BadInput, match=match):
            parse_model(doc, "t")
    with pytest.raises(BadInput, match="needs key 'samples_table'"):
        parse_model({"schema": 1, "primitives": {"T": {"kind": "table"}}}, "t")


def test_shipped_paper_model_loads_and_roundtrips(tmp_path):
    m = load_model("paper")
    assert m.primitives["U1"].displacement.mean.tolist() == [26.9, 5.23, 4.899]
    assert m.primitives["U0"].l_min == 20.0
    again = load_model(save_model(m, tmp_path / "p.json"))
    assert again.primitives.keys() == m.primitives.keys()
    assert again.primitives["U1"].extra == m.primitives["U1"].extra


def test_replace_keeps_the_planner_parameters():
    a = parse_model(DOC, "a")
    b = parse_model({"schema": 1, "primitives": {"U1": {"kind": "gaussian", "mean": [1, 2, 3],
                                                        "cov": np.eye(3).tolist(), "samples": 5}}}, "b")
    u1 = merge_models(a, b, "replace").primitives["U1"]
    assert u1.extra["speed"] == 0.4 and u1.displacement.mean.tolist() == [1, 2, 3]


def test_replacing_u0_with_a_loop_fit_keeps_the_tail_studys_l_min():
    from calibration.fit import RunRecord, fit_primitive

    base = load_model("paper")
    recs = [RunRecord(i, i, (1.5 * d, -0.3 * d, -0.05 * d + 0.01 * i), extra={"d_cm": d})
            for i, d in enumerate((6.0, 10.0, 14.0, 6.0, 10.0, 14.0))]
    new = ModelFile(primitives={"U0": fit_primitive("U0", recs).model}, source="loop", created="2026-12-14")
    merged = merge_models(base, new, mode="replace").primitives["U0"]
    assert merged.l_min == base.primitives["U0"].l_min and merged.extra["per_d"][0] == pytest.approx(1.5)
    assert merged.extra["wrap_radius_cm"] == base.primitives["U0"].extra["wrap_radius_cm"]

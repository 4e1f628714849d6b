"""Primitive models: U0 pulley kinematics (eq 3.8), Gaussian/table sampling, model-file validation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.errors import BadInput
from groundstation.planning.models import load_model, models_dir, parse_model, rotate

MODEL = load_model("paper")


def test_paper_model_holds_the_dissertation_values():
    doc = json.loads((models_dir() / "paper.json").read_text())
    assert doc["schema"] == 1 and "§3.3.4" in doc["source"]
    u1, u2 = MODEL.primitive("U1"), MODEL.primitive("U2")
    assert np.allclose(u1.mean, [0.269, 0.0523, -4.899])            # cw: theta decreases
    assert np.allclose(u1.cov[0, 0], 5.1673e-4) and np.allclose(u1.cov[2, 2], 0.0183)
    assert np.allclose(u2.mean, [0.8004, -0.0457, -4.51])
    assert np.allclose(u2.cov[0, 0], 122e-4) and np.allclose(u2.cov[1, 2], -0.902e-2)
    assert np.allclose(u1.robot_end_cov, np.diag([3e-4, 0.1e-4, 0]))
    assert MODEL.tail_length == pytest.approx(0.70) and MODEL.object_radius == pytest.approx(0.075)
    assert MODEL.primitive("U0").d_range[1] == pytest.approx((0.70 - 0.20) / 2)
    kinds = {n: p.kind for n, p in MODEL.primitives.items()}
    assert kinds == {"U0": "analytic", "U1": "gaussian", "U2": "gaussian", "HOOK_TOW": "table",
                     "SNARE_DRAG": "gaussian", "HOOK_STRIKE": "gaussian"}


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 2 * math.pi), st.sampled_from([-1, 1]),
       st.floats(-2, 2), st.floats(-2, 2), st.floats(0, 6.28))
def test_u0_pulley_kinematics(frac, phi, sense, x, y, th):
    u0 = MODEL.primitive("U0")
    lo, hi = u0.d_range
    d = lo + frac * (hi - lo)
    assert d <= (MODEL.tail_length - 0.20) / 2 + 1e-12          # robot drags 2d <= L - L_min
    disp = rotate(u0.nominal(np.array([d]), sense), np.array([phi]))[0]
    # the object moves d along phi and turns 2d/r in the primitive's sense
    assert disp[0] == pytest.approx(d * math.cos(phi), abs=1e-12)
    assert disp[1] == pytest.approx(d * math.sin(phi), abs=1e-12)
    assert disp[2] == pytest.approx(sense * 2 * d / MODEL.object_radius)
    obj = np.array([[x, y, th]])
    start = u0.start_pose(obj, np.array([phi]), np.array([sense]))[0]
    end = u0.motion_end_pose(obj, np.array([phi]), np.array([sense]), np.array([d]), obj)[0]
    # the robot pulls 2d along phi (on the line pull_offset beside the object) while the object moves d
    off = -sense * u0.pull_offset()
    pull = (x - math.sin(phi) * off, y + math.cos(phi) * off)
    assert end[0] - pull[0] == pytest.approx(2 * d * math.cos(phi), abs=1e-9)
    assert end[1] - pull[1] == pytest.approx(2 * d * math.sin(phi), abs=1e-9)
    assert (start[2] - phi) % (2 * math.pi) == pytest.approx(0, abs=1e-9) or \
        (start[2] - phi) % (2 * math.pi) == pytest.approx(2 * math.pi, abs=1e-9)
    # the noise is small (the analytic model "does include a small variance")
    s = u0.sample(np.random.default_rng(0), np.array([d]), 400, sense)[0]
    assert np.abs(s[:, 0] - d).max() < 0.03


@pytest.mark.parametrize("name", ["U1", "U2", "SNARE_DRAG", "HOOK_STRIKE"])
def test_gaussian_particles_reproduce_mean_and_cov(name):
    prim = MODEL.primitive(name)
    rng = np.random.default_rng(7)
    s = prim.sample(rng, np.zeros(40), 2000).reshape(-1, 3)
    n = s.shape[0]
    se = np.sqrt(np.diag(prim.cov) / n)
    assert np.all(np.abs(s.mean(0) - prim.mean) <= 5 * se + 1e-12)
    cov = np.cov(s.T)
    scale = np.sqrt(np.outer(np.diag(prim.cov), np.diag(prim.cov)))
    assert np.all(np.abs(cov - prim.cov) <= 0.03 * scale + 1e-12)


@settings(max_examples=20, deadline=None)
@given(st.sampled_from(["U1", "U2"]), st.floats(0, 2 * math.pi), st.integers(0, 2**31))
def test_gaussian_world_frame_and_mirror(name, phi, seed):
    prim = MODEL.primitive(name)
    rng = np.random.default_rng(seed)
    s = prim.sample(rng, np.zeros(1), 20000)[0]
    w = rotate(s, np.full(s.shape[0], phi))
    c, sn = math.cos(phi), math.sin(phi)
    r = np.array([[c, -sn], [sn, c]])
    assert np.allclose(w[:, :2].mean(0), r @ prim.mean[:2], atol=5 * math.sqrt(prim.cov[0, 0] / 20000) + 1e-3)
    mirrored = prim.sample(np.random.default_rng(seed), np.zeros(1), 20000, -prim.measured_sense)[0]
    assert np.allclose(mirrored[:, 0], s[:, 0]) and np.allclose(mirrored[:, 1:], -s[:, 1:])


def test_table_kind_resamples_its_rows():
    prim = MODEL.primitive("HOOK_TOW")
    s = prim.sample(np.random.default_rng(1), np.zeros(5), 200).reshape(-1, 3)
    rows = {tuple(np.round(r, 9)) for r in prim.table}
    assert all(tuple(np.round(r, 9)) in rows for r in s)
    assert len({tuple(np.round(r, 9)) for r in s}) == len(rows)


def _doc():
    return json.loads((models_dir() / "paper.json").read_text())


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d["primitives"]["U1"].__setitem__("kind", "magic"), "primitives.U1.kind"),
    (lambda d: d["primitives"]["U1"].__setitem__("cov", [[1, 2], [3, 4]]), "primitives.U1.cov"),
    (lambda d: d["primitives"]["U1"]["cov"][0].__setitem__(1, 9.0), "primitives.U1.cov"),
    (lambda d: d["primitives"]["U2"].pop("mean"), "primitives.U2.mean"),
    (lambda d: d["primitives"]["U0"].__setitem__("L_min_cm", 90.0), "primitives.U0.L_min_cm"),
    (lambda d: d["primitives"]["U0"].__setitem__("rotation", "left"), "primitives.U0.rotation"),
    (lambda d: d.__setitem__("schema", 2), "schema"),
    (lambda d: d["primitives"]["U0"].__setitem__("per_d", [0.0, 0.0, 0.0]), "primitives.U0.per_d"),
    (lambda d: d["primitives"]["U0"].__setitem__("per_d", [1.5, 0.1]), "primitives.U0.per_d"),
    (lambda d: d["primitives"]["U1"].__setitem__("per_d", [1.5, 0.1, 0.0]), "primitives.U1.per_d"),
])
def test_bad_model_file_names_the_key(mutate, key):
    d = _doc()
    mutate(d)
    with pytest.raises(BadInput, match=key.replace(".", r"\.")):
        parse_model(d, "m.json")


def test_model_by_name_or_path(tmp_path):
    p = tmp_path / "mine.json"
    p.write_text(json.dumps(_doc()))
    assert set(load_model(str(p)).primitives) == set(MODEL.primitives)
    with pytest.raises(BadInput, match="not found"):
        load_model("no-such-model")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(BadInput, match="not valid JSON"):
        load_model(str(tmp_path / "bad.json"))


def test_loop_calibrated_u0_predicts_its_measured_displacement_per_d():
    """per_d (calibration/fit.py, U0 through the loop) replaces eq 3.8's (d, 0, 2d/r) in the forward model;
    θ per cm is stored in the entry's rotation sense like every θ, and the other sense mirrors y and θ."""
    d = _doc()
    d["primitives"]["U0"]["per_d"] = [1.5, -0.3, 0.05]          # cm/cm, cm/cm, rad/cm ("cw")
    p = parse_model(d, "m.json").primitive("U0")
    out = p.nominal(np.array([0.10]))[0]
    assert out == pytest.approx([0.15, -0.03, -0.5])            # 0.05 rad/cm cw over 10 cm
    assert p.nominal(np.array([0.10]), sense=1)[0] == pytest.approx([0.15, 0.03, 0.5])
    assert p.d_range == MODEL.primitive("U0").d_range            # travel limits still from L_min (eq 3.8)
    assert MODEL.primitive("U0").per_d is None

"""Calibration files (CONTRACTS.md) and the default field of view."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.errors import BadInput
from groundstation.scenario import load_scenario
from groundstation.tracking.camera_model import (
    default_model,
    load_calibration,
    make_model,
    scaled,
    write_calibration,
)
from groundstation.tracking.geometry import look_down_pose


def test_yaml_round_trip(tmp_path):
    m = make_model(1920, 1080, 1400.0, 1398.0, 955.0, 541.0, dist=[-0.1, 0.02, 0.001, -0.001, 0.003])
    p = write_calibration(tmp_path / "cam.yaml", m, rms=0.21)
    text = p.read_text()
    for key in ("image_width", "image_height", "camera_matrix", "distortion_coefficients"):
        assert key in text
    back = load_calibration(p)
    assert (back.width, back.height) == (1920, 1080)
    assert np.allclose(back.K, m.K) and np.allclose(back.dist, m.dist)


def test_bad_calibration_files(tmp_path):
    with pytest.raises(BadInput, match="not found"):
        load_calibration(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("%YAML:1.0\n---\nimage_width: 640\n")
    with pytest.raises(BadInput, match="missing image_height"):
        load_calibration(bad)


def test_default_model_covers_the_arena():
    sc = load_scenario("paper_fig3_9")
    m = default_model(sc)
    rvec, tvec = look_down_pose(sc.camera)
    aw, ah = sc.arena.size
    pts = np.array([[sx * aw / 2, sy * ah / 2, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    px = m.project(pts, rvec, tvec)
    assert np.all(px >= 0) and np.all(px[:, 0] < m.width) and np.all(px[:, 1] < m.height)
    assert np.min(px[:, 1]) < 0.1 * m.height        # and does not waste the frame


def test_scaled_model():
    m = make_model(1920, 1080, 1400.0)
    s = scaled(m, 960, 540)
    assert s.fx == pytest.approx(700.0) and s.K[0, 2] == pytest.approx((959.5 + 0.5) / 2 - 0.5)
    with pytest.raises(BadInput, match="aspect"):
        scaled(m, 640, 480)

"""Camera calibration round trip: ChArUco views rendered with known intrinsics and distortion."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibration.camera import BoardSpec, calibrate
from groundstation.cli import main
from groundstation.errors import BadInput
from groundstation.tracking.camera_model import load_calibration, make_model
from hil.camera import PlaneRenderer

TRUE = make_model(1280, 720, 900.0, 905.0, 641.0, 358.5, dist=[-0.12, 0.04, 0.0005, -0.0004, 0.0])
PPM = 4000.0  # texture pixels per metre


def _views(spec: BoardSpec, n: int, seed: int = 3) -> list[np.ndarray]:
    r = PlaneRenderer(TRUE)
    if spec.kind == "charuco":
        W, H = (int(round(s * spec.square * PPM)) for s in spec.squares)
        tex = spec.charuco().generateImage((W, H), marginSize=0)
    else:
        q = int(round(spec.square * PPM))
        cells = (np.add.outer(np.arange(spec.squares[1]), np.arange(spec.squares[0])) % 2) * 255
        tex = cv2.resize(cells.astype(np.uint8), None, fx=q, fy=q, interpolation=cv2.INTER_NEAREST)
        tex = cv2.copyMakeBorder(tex, q, q, q, q, cv2.BORDER_CONSTANT, value=255)
    rng = np.random.default_rng(seed)
    ctr = np.array([tex.shape[1] / PPM / 2, tex.shape[0] / PPM / 2, 0.0])
    out = []
    for _ in range(n):
        R = cv2.Rodrigues(np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)]))[0]
        t = np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.05, 0.05), rng.uniform(0.35, 0.55)]) - R @ ctr
        out.append(r.render(tex, PPM, cv2.Rodrigues(R)[0], t, rng=rng))
    return out


@pytest.fixture(scope="module")
def charuco_views():
    return _views(BoardSpec(), 12)


def test_charuco_round_trip(charuco_views):
    res = calibrate(charuco_views, BoardSpec())
    assert res.rms < 0.5
    assert res.model.fx == pytest.approx(TRUE.fx, rel=0.01)
    assert res.model.fy == pytest.approx(TRUE.fy, rel=0.01)
    assert np.allclose(res.model.K[:2, 2], TRUE.K[:2, 2], atol=3.0)
    assert res.model.dist[0] == pytest.approx(-0.12, abs=0.02)


def test_chessboard_round_trip():
    spec = BoardSpec(kind="chessboard", squares=(8, 6), square=0.03)
    res = calibrate(_views(spec, 8, seed=5), spec)
    assert res.rms < 0.5
    assert res.model.fx == pytest.approx(TRUE.fx, rel=0.01)


def test_cli_writes_contract_yaml(tmp_path, charuco_views, capsys):
    for k, v in enumerate(charuco_views[:8]):
        cv2.imwrite(str(tmp_path / f"view{k}.png"), v)
    out = tmp_path / "camera.yaml"
    assert main(["calibrate", "camera", "--images", str(tmp_path), "--out", str(out), "--json"]) == 0
    import json

    doc = json.loads(capsys.readouterr().out)
    assert doc["rms_px"] < 0.5 and len(doc["views_used"]) == 8
    m = load_calibration(out)
    assert (m.width, m.height) == (1280, 720) and m.fx == pytest.approx(TRUE.fx, rel=0.01)


def test_too_few_views(charuco_views):
    blank = [np.full((720, 1280), 128, np.uint8)] * 5
    with pytest.raises(BadInput, match="board found in only 2 of 7"):
        calibrate(charuco_views[:2] + blank, BoardSpec())
    assert main(["calibrate", "camera", "--images", "/nonexistent", "--out", "x.yaml"]) == 2

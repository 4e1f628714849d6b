"""Top-down view: PNG snapshot shows the bodies; MP4 frames are written."""

from __future__ import annotations

import cv2
import numpy as np
from hil_recipes import run, scenario

from hil.view import TopDownView, snapshot
from hil.world import World


def test_snapshot_and_video(tmp_path):
    sc = scenario([("r1", (-1.0, 0.5, 0.0))], [("o1", (0.5, 0.0, 0.0), "star"), ("o2", (0.5, 0.8, 0.0), "square")])
    w = World.from_scenario(sc, seed=1)
    run(w, {"r1": [(0.4, 0.3, 2.0, 0)]}, settle=0.0)
    png = snapshot(w, tmp_path / "snap.png", px_per_m=100)
    img = cv2.imread(str(png))
    assert img.shape == (420, 520, 3)
    view = TopDownView(w, px_per_m=100)
    px = view._px(*w.poses()["o1"][:2])
    assert tuple(img[px[1], px[0]]) == (60, 60, 220)          # the star's body is drawn at its pose
    assert np.count_nonzero(img.sum(axis=2) < 200) > 100      # chain, car and arena outline
    view.open_video(tmp_path / "run.mp4", fps=10)
    for _ in range(5):
        w.step(0.1)
        view.frame()
    view.close()
    cap = cv2.VideoCapture(str(tmp_path / "run.mp4"))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 5

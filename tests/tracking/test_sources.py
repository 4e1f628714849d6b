"""Camera sources: image folders (side-file timestamps or fixed rate), video files, the virtual
source, and the errors for missing or stalled cameras."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from groundstation.errors import BadInput, CameraError
from groundstation.tracking.sources import (
    ImageFolderSource,
    SourceStalled,
    VideoCaptureSource,
    VirtualSource,
    open_source,
)
from hil.camera import FolderWriter


def _frames(n=3):
    return [np.full((48, 64), 20 * k, np.uint8) for k in range(n)]


def test_folder_round_trip_with_timestamps(tmp_path):
    with FolderWriter(tmp_path) as w:
        for k, f in enumerate(_frames()):
            w.write(f, 0.5 + 0.1 * k)
    src = open_source(str(tmp_path))
    got = []
    while (f := src.read()) is not None:
        got.append(f)
    assert [f.index for f in got] == [0, 1, 2]
    assert [round(f.t, 6) for f in got] == [0.5, 0.6, 0.7]
    assert got[2].image[0, 0] == 40


def test_folder_fixed_rate_and_natural_order(tmp_path):
    for name, v in (("img10.png", 10), ("img2.png", 2), ("img1.png", 1)):
        cv2.imwrite(str(tmp_path / name), np.full((8, 8), v, np.uint8))
    src = ImageFolderSource(tmp_path, fps=10)
    vals = [(f.image[0, 0], f.t) for f in iter(src.read, None)]
    assert vals == [(1, 0.0), (2, 0.1), (10, 0.2)]


def test_folder_errors(tmp_path):
    with pytest.raises(CameraError, match="not found"):
        open_source(str(tmp_path / "nope"))
    with pytest.raises(CameraError, match="no images"):
        ImageFolderSource(tmp_path)
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((4, 4), np.uint8))
    (tmp_path / "timestamps.txt").write_text("b.png 0.1\n")
    with pytest.raises(BadInput, match="no timestamp for a.png"):
        ImageFolderSource(tmp_path)
    (tmp_path / "timestamps.txt").write_text("a.png zero\n")
    with pytest.raises(BadInput, match="timestamps.txt:1"):
        ImageFolderSource(tmp_path)


def test_video_file(tmp_path):
    path = tmp_path / "v.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    if not vw.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    for f in _frames(4):
        vw.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
    vw.release()
    src = open_source(str(path))
    got = list(iter(src.read, None))
    assert len(got) == 4 and got[0].image.shape[:2] == (48, 64)
    assert got[1].t > got[0].t
    with pytest.raises(CameraError, match="not found"):
        VideoCaptureSource(str(tmp_path / "missing.avi"))


def test_missing_camera_index():
    with pytest.raises(CameraError, match="cannot open camera source"):
        VideoCaptureSource("57")


def test_virtual_source():
    src = VirtualSource()
    src.push(np.zeros((4, 4), np.uint8), 0.1)
    f = src.read()
    assert f.index == 0 and f.t == 0.1
    with pytest.raises(SourceStalled, match="no frame queued"):
        src.read()
    assert isinstance(SourceStalled("x"), CameraError)
    src.close()
    assert src.read() is None

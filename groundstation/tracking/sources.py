"""Camera sources behind one small interface (like python-can's BusABC: many backends, plain data out).

`source.read()` returns the next `Frame` or None at the end of a finite stream (video file, image
folder, a closed virtual camera). A live source (device index, URL) that stops delivering frames
raises `SourceStalled` (a `CameraError`) after `stall_timeout` seconds of failed reads; the fleet
layer catches it and stops the cars (see README.md). Opening a missing or failing camera raises
`CameraError` with the reason and the fix.
"""

from __future__ import annotations

import collections
import re
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from groundstation.errors import BadInput, CameraError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")
TIMESTAMPS_FILE = "timestamps.txt"


class SourceStalled(CameraError):
    """A live camera delivered no frame for longer than its stall timeout during a run."""


@dataclass(frozen=True, eq=False)
class Frame:
    index: int
    t: float                                   # seconds (source clock: file time, side file, or caller's)
    image: np.ndarray = field(repr=False)      # uint8, grey (H, W) or BGR (H, W, 3)


class FrameSource(Protocol):
    name: str

    def read(self) -> Frame | None: ...

    def close(self) -> None: ...


class VideoCaptureSource:
    """OpenCV VideoCapture: a device index ("0"), a video file, or a stream URL (rtsp://, http://)."""

    def __init__(self, spec: str | int, stall_timeout: float = 2.0, fps: float | None = None):
        self.name = str(spec)
        self.live = isinstance(spec, int) or str(spec).isdigit() or "://" in str(spec)
        target: str | int = int(spec) if str(spec).isdigit() else str(spec)
        if not self.live and not Path(str(spec)).is_file():
            raise CameraError(f"video file {spec} not found; give a camera index, a video file, an image folder "
                              "or a URL")
        self._url = target if isinstance(target, str) and "://" in target else None
        if self._url is not None:
            self._cap = self._open_stream(self._url)
        else:
            self._cap = cv2.VideoCapture(target)
        if not self._cap.isOpened():
            raise CameraError(f"cannot open camera source {spec!r}: check that the device is connected and not in "
                              "use, the file is a readable video, or the URL is reachable")
        self.stall_timeout = stall_timeout
        rate = fps or self._cap.get(cv2.CAP_PROP_FPS) or 30.0
        self._dt = 1.0 / rate if rate > 0 else 1.0 / 30
        self._k = 0
        self._t0 = time.monotonic()

    def read(self) -> Frame | None:
        deadline = time.monotonic() + self.stall_timeout
        while True:
            ok, img = self._cap.read()
            if ok and img is not None:
                if self.live:
                    t = time.monotonic() - self._t0
                else:
                    ms = self._cap.get(cv2.CAP_PROP_POS_MSEC)
                    t = ms / 1000.0 if ms and ms > 0 else self._k * self._dt
                f = Frame(self._k, t, img)
                self._k += 1
                return f
            if not self.live:
                return None
            if self._url is not None:
                # FFmpeg ends an HTTP stream at its read timeout and never reads it again: a camera silent for
                # over 1 s (a network hiccup, the HIL's camera dropout) was lost for the rest of the run and the
                # tracking guard stopped every car 5 s later (issue 30); so open the stream again
                self._cap.release()
                self._cap = self._open_stream(self._url)
            if time.monotonic() > deadline:
                raise SourceStalled(f"camera {self.name!r} delivered no frame for {self.stall_timeout:.1f} s; "
                                    "check the cable/stream")
            time.sleep(0.01)

    @staticmethod
    def _open_stream(url: str) -> Any:
        """A network stream with a bounded open and read (a dead IP camera must not block its reader forever)."""
        return cv2.VideoCapture(url, cv2.CAP_FFMPEG, [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, 5000,
                                                      cv2.CAP_PROP_READ_TIMEOUT_MSEC, 1000])

    def close(self) -> None:
        self._cap.release()


class ImageFolderSource:
    """Images of a folder in name order (natural sort); timestamps from `timestamps.txt` (lines
    `<file name> <t seconds>`, as `hil.camera.FolderWriter` writes) or a fixed frame rate."""

    def __init__(self, folder: str | Path, fps: float = 30.0):
        self.folder = Path(folder)
        self.name = str(folder)
        if not self.folder.is_dir():
            raise CameraError(f"image folder {folder} not found")
        self.files = sorted((p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES),
                            key=lambda p: _natural(p.name))
        if not self.files:
            raise CameraError(f"image folder {folder} holds no images ({', '.join(IMAGE_SUFFIXES)})")
        if fps <= 0:
            raise BadInput(f"--fps must be > 0, got {fps}")
        self._times = self._read_times(fps)
        self._k = 0

    def _read_times(self, fps: float) -> list[float]:
        side = self.folder / TIMESTAMPS_FILE
        if not side.is_file():
            return [k / fps for k in range(len(self.files))]
        table: dict[str, float] = {}
        for n, line in enumerate(side.read_text(encoding="utf-8").splitlines(), 1):
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            try:
                table[parts[0]] = float(parts[1])
            except (IndexError, ValueError):
                raise BadInput(f"{side}:{n}: expected '<file name> <seconds>', got {line!r}") from None
        missing = [p.name for p in self.files if p.name not in table]
        if missing:
            raise BadInput(f"{side}: no timestamp for {missing[0]} (and {len(missing) - 1} more); add lines "
                           "'<file name> <seconds>' or delete the file to use a fixed rate")
        return [table[p.name] for p in self.files]

    def read(self) -> Frame | None:
        if self._k >= len(self.files):
            return None
        p = self.files[self._k]
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise CameraError(f"cannot read image {p}; the file is damaged or not an image")
        if img.dtype != np.uint8:
            img = cv2.convertScaleAbs(img, alpha=255.0 / max(1, int(img.max())))
        if img.ndim == 3 and img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
        f = Frame(self._k, self._times[self._k], img)
        self._k += 1
        return f

    def close(self) -> None:
        pass


class VirtualSource:
    """Frames pushed by the HIL orchestrator (`push(image, t)`); `read()` takes the oldest.

    `read()` returns None when nothing is queued and `close()` was called; when empty but open it
    waits up to `stall_timeout` s (0: do not wait) and then raises `SourceStalled`, so a stalled
    renderer surfaces the same way as a dead camera.
    """

    def __init__(self, name: str = "virtual", maxlen: int = 4, stall_timeout: float = 0.0):
        self.name = name
        self.stall_timeout = stall_timeout
        self._q: collections.deque[Frame] = collections.deque(maxlen=maxlen)
        self._cv = threading.Condition()
        self._k = 0
        self._closed = False

    def push(self, image: np.ndarray, t: float) -> None:
        with self._cv:
            self._q.append(Frame(self._k, float(t), image))
            self._k += 1
            self._cv.notify()

    def read(self) -> Frame | None:
        with self._cv:
            if not self._q and not self._closed and self.stall_timeout > 0:
                self._cv.wait_for(lambda: self._q or self._closed, timeout=self.stall_timeout)
            if self._q:
                return self._q.popleft()
            if self._closed:
                return None
        raise SourceStalled(f"virtual camera {self.name!r} has no frame queued; the renderer stopped")

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()


def open_source(spec: str | int, fps: float = 30.0) -> FrameSource:
    """A source from a CLI spec: camera index, image folder, video file or URL."""
    s = str(spec)
    if s.isdigit() or "://" in s:
        return VideoCaptureSource(s)
    p = Path(s)
    if p.is_dir():
        return ImageFolderSource(p, fps=fps)
    if p.is_file():
        return VideoCaptureSource(s, fps=None)
    raise CameraError(f"camera source {s!r} not found: give a camera index (0), a video file, an image folder "
                      "or a stream URL")


def _natural(name: str) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]

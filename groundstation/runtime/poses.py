"""Pose sources of the runtime: what the tracker (or physics) knows, with each entity's capture time.

Why: the loop must not care whether poses come from a camera in the lab, rendered HIL frames or
physics truth; and what it records and reports must be what is known (the last tracked pose and
when it was captured), never an empty sample of a cycle that had no new frame.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from groundstation.errors import CameraError
from groundstation.geometry import Pose
from groundstation.tracking.sources import SourceStalled


@dataclass(frozen=True)
class PoseSample:
    """Every entity the source tracks now, with the capture time (runtime clock) of its pose."""

    poses: dict[str, Pose] = field(default_factory=dict)
    stopped: dict[str, bool] = field(default_factory=dict)
    captured: dict[str, float] = field(default_factory=dict)
    new: bool = False                   # a frame (or physics sample) arrived since the previous read
    ended: str | None = None            # the source ended or failed: why (the runtime stops every car)

    def fresh(self, now: float, max_age: float) -> PoseSample:
        """Only the entities whose pose is at most `max_age` s old: what the executive may act on."""
        keep = [k for k, t in self.captured.items() if now - t <= max_age and k in self.poses]
        return PoseSample({k: self.poses[k] for k in keep}, {k: self.stopped.get(k, False) for k in keep},
                          {k: self.captured[k] for k in keep}, self.new, self.ended)


class PoseSource(Protocol):
    """Backends: `TrackerPoses` (frames pushed by the HIL camera), `CameraPoses` (a lab camera read in
    a thread), `hil.backends.TruthPoses` (physics truth)."""

    def read(self, now: float) -> PoseSample: ...

    def close(self) -> None: ...


class TrackerPoses:
    """The Tracker over frames handed to `frame(image, t)` (t on the runtime clock).

    The sample holds each entity's last tracked pose and the capture time of the frame it was
    tracked in, so a cycle between frames reports the same knowledge, not an empty one. A dropped
    frame (`frame_ok(t)` false: an injected camera dropout) never reaches the tracker.
    """

    def __init__(self, tracker: Any, frame_ok: Callable[[float], bool] | None = None) -> None:
        self.tracker = tracker
        self.frame_ok = frame_ok
        self.frames = 0
        self._poses: dict[str, Pose] = {}
        self._stopped: dict[str, bool] = {}
        self._captured: dict[str, float] = {}
        self._new = False
        self.last_state: Any = None
        self.last_image: Any = None          # the newest tracked frame (the live view shows it on request)
        self._ahead: tuple[Any, float, bool, Any] | None = None   # (image, t, frame_ok, state) of track()
        self._markers: set[int] = set()      # floor markers seen in any tracked frame (markers_seen_so_far)

    def track(self, image: Any, t: float) -> None:
        """Track a frame ahead of its delivery (the HIL calls this in its camera thread as soon as the
        frame is rendered, so the tracking overlaps the physics); `frame(image, t)` then publishes
        the state. Frames must be tracked in the order they are delivered."""
        ok = self.frame_ok is None or self.frame_ok(t)
        self._ahead = (image, t, ok, self.tracker.update(image, t) if ok else None)

    def frame(self, image: Any, t: float) -> None:
        ahead, self._ahead = self._ahead, None
        if ahead is not None and ahead[0] is image and ahead[1] == t:
            if not ahead[2]:
                return
            st = ahead[3]
        else:
            if self.frame_ok is not None and not self.frame_ok(t):
                return
            st = self.tracker.update(image, t)
        self._publish(image, t, st)

    def _publish(self, image: Any, t: float, st: Any) -> None:
        """Make a tracked frame's state what `read` reports."""
        self.last_state = st
        self.last_image = image
        self._markers.update(getattr(st, "markers_seen", ()))    # (a tracker without floor markers: none)
        self.frames += 1
        self._new = True
        for k, p in st.poses().items():
            self._poses[k] = p
            self._captured[k] = t
            e = st.entities.get(k)
            self._stopped[k] = bool(e.stopped) if e is not None else False

    @property
    def markers_seen_so_far(self) -> frozenset[int]:
        """Every floor marker seen in a tracked frame since the start.

        Why not the last state's: markers are only detected on the tracker's full passes, and a
        threaded camera publishes only the newest tracked frame, so the frames that saw them may never
        be read (preflight reported 0/4 markers under load while its arena fit had used all four)."""
        return frozenset(self._markers)

    def read(self, now: float) -> PoseSample:
        new, self._new = self._new, False
        return PoseSample(dict(self._poses), dict(self._stopped), dict(self._captured), new)

    def close(self) -> None:
        pass


class CameraPoses(TrackerPoses):
    """A lab camera (any `FrameSource`) read in a background thread; the newest frame is tracked in a
    second one.

    Why a thread: a camera or network stream blocks in `read()`; the control loop must keep polling
    the links at its own rate and notice a stream that stopped (the tracking guard then stops every
    car), and older frames queued by the driver are useless for control. Why tracking in another:
    tracking a 1920x1080 frame took the loop's cycle, and under load (two busy processes beside a
    run) a car's pose aged past the 1 s tracking limit while its script ran (issue 30); OpenCV's
    detector releases the GIL, so it now runs beside the loop and only the newest frame is tracked.
    """

    def __init__(self, source: Any, tracker: Any, clock: Callable[[], float]) -> None:
        super().__init__(tracker)
        self.source = source
        self.clock = clock
        self._lock = threading.Lock()
        self._latest: tuple[Any, float] | None = None
        self._tracked: tuple[Any, float, Any] | None = None     # newest tracked frame, its time and state
        self._fresh = threading.Condition(self._lock)
        self._ended: str | None = None
        self._stop = threading.Event()
        self.frames_read = 0
        self._thread = threading.Thread(target=self._reader, name="tailbot-camera", daemon=True)
        self._thread.start()
        self._tracking = threading.Thread(target=self._track_newest, name="tailbot-tracking", daemon=True)
        self._tracking.start()

    def _track_newest(self) -> None:
        """Track the newest frame read, again and again (frames that came meanwhile are skipped)."""
        while not self._stop.is_set():
            with self._fresh:
                while self._latest is None and not self._stop.is_set():
                    self._fresh.wait(0.1)
                latest, self._latest = self._latest, None
            if latest is None:
                continue
            try:
                st = self.tracker.update(latest[0], latest[1])
            except Exception as exc:  # noqa: BLE001 - a tracker failure ends the stream, reported by the loop
                self._ended = f"tracking failed: {type(exc).__name__}: {exc}"
                return
            with self._lock:
                self._tracked = (latest[0], latest[1], st)
                self._markers.update(getattr(st, "markers_seen", ()))    # also from frames newer ones replace

    def _reader(self) -> None:
        try:
            self._read_frames()
        finally:                  # the source is released by the thread that reads it (OpenCV is not
            try:                  # safe against a release() during a blocked read() in another thread)
                self.source.close()
            except Exception:  # noqa: BLE001 - closing a dead camera must not raise in a daemon thread
                pass

    def _read_frames(self) -> None:
        pace = not getattr(self.source, "live", False)     # a recording plays at its own frame times
        t_first: float | None = None
        w_first = time.monotonic()
        while not self._stop.is_set():
            try:
                f = self.source.read()
            except SourceStalled:
                # a live camera silent for its stall timeout: not the end of the stream; the loop's
                # tracking guard decides (the same limit as in the HIL), and this thread stays responsive
                continue
            except CameraError as exc:
                self._ended = f"camera failed: {exc}"
                return
            except Exception as exc:  # noqa: BLE001 - a driver error ends the stream, reported by the loop
                self._ended = f"camera failed: {type(exc).__name__}: {exc}"
                return
            if f is None:
                self._ended = "the camera stream ended"
                return
            if pace:
                if t_first is None:
                    t_first, w_first = f.t, time.monotonic()
                delay = (f.t - t_first) - (time.monotonic() - w_first)
                if delay > 0:
                    self._stop.wait(delay)
            with self._fresh:
                self._latest = (f.image, self.clock())
                self.frames_read += 1
                self._fresh.notify()

    def wait_first_frame(self, timeout: float) -> bool:
        """True once a frame has arrived (or False after `timeout` s, or when the stream ended)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if self._latest is not None or self._tracked is not None or self.frames_read:
                    return True
            if self._ended is not None:
                return False
            time.sleep(0.01)
        return False

    def read(self, now: float) -> PoseSample:
        with self._lock:
            latest, self._tracked = self._tracked, None
        if latest is not None:
            self._publish(*latest)
        s = super().read(now)
        if self._ended is not None and latest is None:
            return PoseSample(s.poses, s.stopped, s.captured, s.new, self._ended)
        return s

    def close(self) -> None:
        """Stop reading; the reader thread releases the source (a stream stalled in read() is left to
        its own timeout: the thread is a daemon)."""
        self._stop.set()
        self._thread.join(timeout=3.0)
        self._tracking.join(timeout=3.0)

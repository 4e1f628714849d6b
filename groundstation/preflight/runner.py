"""The preflight's thin I/O shell: ask every car, watch the camera for a window, then judge.

Why one runner: `tailbot preflight` and `tailbot run` (after the cars are heard and the camera
opened, before anything is armed) must run the same checks on the same measurements. The judging
is pure (camera.py, cars.py); this module only gathers: each car's parameters, AUTOPILOT_VERSION
(MAV_CMD_REQUEST_MESSAGE, the MAVLink way), TIMESYNC round trips, heartbeat and dock status, and the
camera's frames through the same Tracker the run uses.
"""

from __future__ import annotations

import shutil
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from groundstation.fleet.link import CarLink
from groundstation.fleet.loop import Fleet
from groundstation.fleet.wire import Outgoing
from groundstation.preflight.camera import CameraObs, camera_checks, scene_checks
from groundstation.preflight.cars import CarObs, RunPlan, VersionReport, car_checks
from groundstation.preflight.checklist import Checklist, Result, check
from groundstation.preflight.limits import Limits
from groundstation.runtime.lab import signing_diagnosis
from groundstation.scenario import Scenario
from protocol.build import BuildId, build_identity

MAV_CMD_REQUEST_MESSAGE = 512
AUTOPILOT_VERSION_ID = 148


class FrameMeter:
    """Wraps a FrameSource: arrival time (monotonic) and size of every frame the reader thread gets."""

    def __init__(self, source: Any) -> None:
        self.source = source
        self.name = getattr(source, "name", "camera")
        self.live = getattr(source, "live", False)
        self.times: deque[float] = deque(maxlen=4096)     # the run keeps reading through it
        self.size: tuple[int, int] | None = None

    def read(self) -> Any:
        f = self.source.read()
        if f is not None:
            self.times.append(time.monotonic())
            self.size = (int(f.image.shape[1]), int(f.image.shape[0]))
        return f

    def close(self) -> None:
        self.source.close()


class _Tap:
    """Keeps the answers the fleet's session ignores (AUTOPILOT_VERSION, TIMESYNC) for one car.

    Wraps the session's `receive` for the preflight only (`close` restores it): the run's sessions
    have no use for these messages, and the preflight must not change the fleet's code path."""

    def __init__(self, link: CarLink) -> None:
        self.session = link.session
        self.inner = self.session.receive
        self.version: dict[str, Any] | None = None
        self.sent: dict[int, float] = {}             # ts1 (ns) -> monotonic send time
        self.rtts: list[float] = []
        self.session.receive = self.receive          # type: ignore[method-assign]

    def receive(self, now: float, name: str, sysid: int, compid: int, fields: dict[str, Any]) -> None:
        if sysid == self.session.target[0]:
            if name == "AUTOPILOT_VERSION":
                self.version = fields
            elif name == "TIMESYNC" and int(fields.get("tc1", 0)) != 0:
                t = self.sent.pop(int(fields.get("ts1", -1)), None)
                if t is not None:
                    self.rtts.append(time.monotonic() - t)
        self.inner(now, name, sysid, compid, fields)

    def close(self) -> None:
        try:
            del self.session.receive
        except AttributeError:
            pass


def _text8(v: Any) -> str:
    b = bytes(v) if not isinstance(v, (bytes, str)) else (v.encode() if isinstance(v, str) else v)
    return b.split(b"\0")[0].decode(errors="replace")


def version_report(fields: Mapping[str, Any]) -> VersionReport:
    return VersionReport(int(fields.get("flight_sw_version", 0)), _text8(fields.get("flight_custom_version", b"")),
                         _text8(fields.get("middleware_custom_version", b"")))


def heard(link: CarLink) -> bool:
    """A car HEARTBEAT seen and its system id adopted (as `wait_for_cars` judges it)."""
    return link.session.connected and not link.discover


def wait_heard(fleet: Fleet, clock: Callable[[], float], timeout: float) -> None:
    """Poll until every car is heard or `timeout` s passed (the link check names the silent ones)."""
    deadline = time.monotonic() + timeout
    while not all(heard(k) for k in fleet.links.values()) and time.monotonic() < deadline:
        fleet.poll(clock())
        time.sleep(0.02)


@dataclass
class _Cam:
    markers: set[int]
    fitted: bool = False
    rms: float | None = None
    frame: int = -1


def gather(fleet: Fleet, urls: Mapping[str, str], poses: Any, meter: FrameMeter | None, clock: Callable[[], float],
           lim: Limits) -> tuple[list[CarObs], CameraObs | None]:
    """Ask every heard car and watch the camera (`poses`: a CameraPoses over `meter`) for the window."""
    links = fleet.links
    on = [c for c, k in links.items() if heard(k)]
    taps = {c: _Tap(links[c]) for c in on}
    now = clock()
    fetch = {c: links[c].session.fetch_params(now) for c in on}
    vreq = {c: links[c].session.command(now, MAV_CMD_REQUEST_MESSAGE, AUTOPILOT_VERSION_ID) for c in on}
    resent: set[str] = set()
    t0 = time.monotonic()
    next_sync = t0
    cam = _Cam(set())
    last_sample: Any = None
    try:
        while True:
            now = clock()
            fleet.poll(now)
            if poses is not None:
                last_sample = poses.read(now)
                st = getattr(poses, "last_state", None)
                if st is not None and st.frame != cam.frame:
                    cam.frame = st.frame
                    cam.markers.update(getattr(poses, "markers_seen_so_far", st.markers_seen))
                    cam.fitted, cam.rms = st.camera_from_markers, st.camera_rms_px
            mono = time.monotonic()
            if mono >= next_sync:
                next_sync = mono + 0.15
                for c in on:
                    if len(taps[c].rtts) < lim.timesync_samples and len(taps[c].sent) < 20:
                        ts1 = time.monotonic_ns()
                        taps[c].sent[ts1] = time.monotonic()
                        links[c].send(Outgoing("TIMESYNC", {"tc1": 0, "ts1": ts1}))
            for c in on:     # the ACK arrived but the message was lost: ask once more
                op = vreq[c]
                if (op.done and op.ok and taps[c].version is None and c not in resent and op.finished_at is not None
                        and now - op.finished_at > 1.0):
                    resent.add(c)
                    vreq[c] = links[c].session.command(now, MAV_CMD_REQUEST_MESSAGE, AUTOPILOT_VERSION_ID)
            cars_done = all(fetch[c].done and (taps[c].version is not None or (vreq[c].done and not vreq[c].ok))
                            and len(taps[c].rtts) >= lim.timesync_samples and links[c].session.dock is not None
                            for c in on)
            times = meter.times if meter is not None else []
            cam_done = meter is None or (bool(times) and mono - times[0] >= lim.window) or (
                not times and mono - t0 >= lim.window + 2.0)
            if (cars_done and cam_done) or mono - t0 > lim.timeout + lim.window:
                break
            time.sleep(0.01)
    finally:
        for t in taps.values():
            t.close()
    cars = []
    for c, link in links.items():
        s = link.session
        if c not in taps:
            cars.append(CarObs(c, urls[c], False, diagnosis=signing_diagnosis(link), link_signed=link.signed))
            continue
        tap, f, v = taps[c], fetch[c], vreq[c]
        cars.append(CarObs(
            c, urls[c], True, version=version_report(tap.version) if tap.version is not None else None,
            version_error=None if tap.version is not None else (v.error or "no answer"),
            link_signed=link.signed, peer_signed=s.peer_signed,
            params={k: p.value for k, p in s.params.params.items()} if f.done and f.ok else None,
            params_error=f.error if f.done else "no answer in time", estop=s.estop_latched,
            hall=None if s.dock is None else int(s.dock["hall"]), rtts=tuple(tap.rtts)))
    return cars, _camera_obs(poses, meter, cam, last_sample, clock()) if meter is not None else None


def _camera_obs(poses: Any, meter: FrameMeter, cam: _Cam, sample: Any, now: float) -> CameraObs:
    times = list(meter.times)
    window = (time.monotonic() - times[0]) if times else 0.0
    tracker = poses.tracker
    sc = tracker.scenario
    return CameraObs(
        source=meter.name, frame_times=tuple(times), window_s=window, frame_size=meter.size,
        calibration_size=(tracker.model.width, tracker.model.height),
        calibration_from=str(sc.camera.calibration) if sc.camera.calibration else "default model",
        markers_seen=frozenset(cam.markers), fitted=cam.fitted, rms_px=cam.rms,
        poses=dict(sample.poses) if sample is not None else {},
        ages={k: max(0.0, now - t) for k, t in sample.captured.items()} if sample is not None else {})


def run_plan(sc: Scenario, signed: bool, clear_estop: bool = False) -> RunPlan:
    """What the run's executive will do at arming (multi-object runs set STEER_MAX on every car)."""
    from groundstation.fleet.scripts import CarLimits

    arm: dict[str, float] = {}
    if sc.task.kind != "single":
        from groundstation.executive_multi import MultiConfig

        lock = MultiConfig().steer_lock
        if lock is not None:
            arm["STEER_MAX"] = lock
    return RunPlan(signed=signed, clear_estop=clear_estop, arm_params=arm, turning_radius=CarLimits().turning_radius)


def disk_check(folder: Path, cars: int, max_time: float, lim: Limits) -> Result:
    p = folder.resolve()
    while not p.exists() and p != p.parent:
        p = p.parent
    free = shutil.disk_usage(p).free
    need = lim.disk_base + lim.disk_per_car_s * cars * int(max_time)
    return check("disk", "disk", free >= need, f"{free / 1e9:.1f} GB free at {p}", f">= {need / 1e9:.2f} GB",
                 f"free disk space at {p} or give --out on a larger disk")


def judge(sc: Scenario, cars: list[CarObs], cam: CameraObs | None, camera_error: str | None, plan: RunPlan,
          lim: Limits, *, records: Path, max_time: float, skips: frozenset[str] = frozenset(),
          own: BuildId | None = None, body_radius: float | None = None, time_s: float = 0.0) -> Checklist:
    """Every check on what was gathered (pure but for the disk query)."""
    own = own or build_identity()
    if body_radius is None:
        from groundstation.planning.models import RobotModel

        body_radius = RobotModel().body_radius
    results: list[Result] = []
    if cam is None:
        cam = CameraObs(error=camera_error or "not opened")
    results += camera_checks(sc, cam, lim)
    if cam.error is None:
        results += scene_checks(sc, cam, lim, body_radius)
    results += car_checks(sc, cars, own, plan, lim)
    results.append(disk_check(records, len(sc.robots), max_time, lim))
    return Checklist.of(results, skips, time_s)


def preflight(sc: Scenario, fleet: Fleet, urls: Mapping[str, str], poses: Any, meter: FrameMeter | None,
              clock: Callable[[], float], plan: RunPlan, *, records: Path, max_time: float,
              skips: frozenset[str] = frozenset(), camera_error: str | None = None, lim: Limits | None = None,
              started: float | None = None) -> Checklist:
    """Gather and judge; the links must be open (silent cars fail the `link` check). `started`: the
    monotonic time the preflight began (before connecting), for the checklist's time."""
    lim = lim or Limits()
    t0 = time.monotonic() if started is None else started
    cars, cam = gather(fleet, urls, poses, meter, clock, lim)
    return judge(sc, cars, cam, camera_error, plan, lim, records=records, max_time=max_time, skips=skips,
                 time_s=time.monotonic() - t0)


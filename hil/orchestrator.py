"""Lockstep HIL orchestrator: physics, firmware ticks, radios, camera frames and the simulated clock.

Everything advances on one integer-microsecond timeline, so a run is deterministic for a seed (as
far as the parts inside the loop go; a ground station reading its pty on the wall clock sees the
bytes at whatever sim time they arrive) and as fast as the parts allow. In real-time mode the loop
sleeps so that sim time tracks the wall clock (times `rate`).

Per physics substep (1-2 ms): pty bytes from the ground station go into the car's radio, bytes the
radio delivered to the ground go out of the pty; each firmware whose tick is due gets its sensors
and the radio bytes for its UART and returns actuators (applied to the world) and UART bytes (into
the radio); a camera frame is rendered at 30 Hz and handed to the callbacks; then the world steps.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from groundstation.errors import BadInput
from groundstation.scenario import Scenario, load_scenario
from hil.params import PhysicsParams
from hil.radio import PtyEndpoint, RadioLink, RadioParams
from hil.tempdirs import owned_tempdir
from hil.world import World


class Firmware(Protocol):
    """What the orchestrator needs from a firmware process (hil.firmware_runner.FirmwareProcess)."""

    tick_us: int

    def start(self) -> dict: ...
    def tick(self, t_us: int, sensors: dict, rx: bytes = b"") -> tuple[dict, bytes]: ...
    # optional: tick_send(t_us, sensors, rx) + tick_recv() -> (actuators, tx), tick() in two halves
    def reboot(self) -> dict: ...
    def close(self) -> None: ...


FirmwareFactory = Callable[[str, int, Path], Firmware]
FrameCallback = Callable[[np.ndarray, float], Any]


class SimClock:
    """Simulated time the ground station reads instead of the wall clock (seconds since the run began)."""

    def __init__(self) -> None:
        self._t_us = 0

    def now(self) -> float:
        return self._t_us * 1e-6

    def now_us(self) -> int:
        return self._t_us

    monotonic = now

    def set_us(self, t_us: int) -> None:
        """Set by the orchestrator's step loop only; the ground station just reads the clock."""
        self._t_us = t_us


def _real_firmware(python: str, heap: str | None = None) -> FirmwareFactory:
    def make(robot_id: str, sysid: int, data_dir: Path) -> Firmware:
        from hil.firmware_runner import FirmwareProcess

        return FirmwareProcess(sysid, data_dir, python=python, heap=heap)

    return make


class Orchestrator:
    """Runs one scenario in the HIL harness; see hil/README.md for the API."""

    def __init__(self, scenario: Scenario | str | Path | None, seed: int | None = None, python: str = "micropython",
                 camera: bool = True, realtime: bool = False, radio_params: RadioParams | None = None,
                 physics: PhysicsParams | None = None, data_dir: str | Path | None = None,
                 firmware_factory: FirmwareFactory | None = None, camera_hz: float = 30.0, rate: float = 1.0,
                 pty: bool = True, radio_period: float = 0.001, camera_latency: float = 0.02,
                 endpoints: dict[str, Any] | None = None, heap: str | None = None):
        if not isinstance(scenario, Scenario):
            scenario = load_scenario(scenario)
        self.scenario = scenario
        self.seed = scenario.seed if seed is None else int(seed)
        if camera_hz <= 0 or rate <= 0:
            raise BadInput(f"camera_hz ({camera_hz}) and rate ({rate}) must be > 0")
        if not 0 <= camera_latency < 1 / camera_hz:
            raise BadInput(f"camera_latency {camera_latency} s must be >= 0 and below one frame ({1 / camera_hz:.4f} s)")
        self.world = World.from_scenario(scenario, self.seed, physics)
        self.clock = SimClock()
        self.realtime, self.rate = bool(realtime), float(rate)
        hil = scenario.hil or {}
        if radio_params is None:
            radio_params = RadioParams.from_table(hil.get("radio"))
        self.radio_params = radio_params.validate()
        ids = [r.id for r in scenario.robots]
        seeds = np.random.SeedSequence(self.seed).spawn(len(ids) + 1)
        self.radios = {rid: RadioLink(self.radio_params, int(s.generate_state(1)[0]))
                       for rid, s in zip(ids, seeds[:-1], strict=True)}
        # the ground station's end of each car's radio: a pty (default), or any object with
        # read() -> bytes / write(bytes) / close(), e.g. a TCP server (`tailbot sim serve`)
        if endpoints is not None:
            self.ptys = dict(endpoints)
        else:
            self.ptys = {rid: PtyEndpoint() for rid in ids} if pty else {}
        self._own_dir = data_dir is None
        self.data_dir = owned_tempdir("tailbot-hil-") if data_dir is None else Path(data_dir)
        if heap is not None:
            from hil.firmware_runner import parse_heap

            try:
                parse_heap(heap)
            except ValueError as exc:
                raise BadInput(f"--heap: {exc}") from None
        # heap: the firmware's MicroPython heap (None: the board file's declared heap)
        factory = firmware_factory or _real_firmware(python, heap)
        self.sysids = {rid: i + 1 for i, rid in enumerate(ids)}
        self.firmware = {rid: factory(rid, self.sysids[rid], self.data_dir / rid) for rid in ids}
        self.actuators: dict[str, dict] = {rid: {"speed": 0.0, "steer": 0.0, "hook": 0, "led": 0} for rid in ids}
        self._camera = None
        if camera:
            try:
                from hil.camera import VirtualCamera
            except ImportError as exc:
                raise BadInput(f"camera=True needs hil/camera.py ({exc}); pass camera=False") from exc
            self._camera = VirtualCamera(scenario, int(seeds[-1].generate_state(1)[0]))
        self.camera_period_us = 1e6 / camera_hz
        self._cam_latency_us = int(round(camera_latency * 1e6))
        self._cam_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="hil-cam")
        self._pending_frame: tuple[int, float, Any] | None = None     # (deliver at µs, capture t, future)
        # deliver a due frame that is still being rendered/tracked only when deliver_due() asks (the
        # pose source's read): set by a consumer that reads frames only through that call
        self.defer_frames = False
        self._last_substep_us = -1
        self._frame_cbs: list[FrameCallback] = []
        self._frame_ahead: list[FrameCallback] = []
        self._periodic: list[list] = []          # [period_us, next_us, callback]
        self._dt_us = int(round(self.world.params.dt * 1e6))
        self._radio_us = max(self._dt_us, int(round(radio_period * 1e6)))
        self._next_tick: dict[str, int] = {}
        self._ahead: dict[str, int] = {}           # car -> tick time started by send_ahead(), uncollected
        self._next_radio = 0
        self._frame_index = 0
        self._pool = ThreadPoolExecutor(max_workers=max(1, len(ids)), thread_name_prefix="hil-fw")
        self._started = False
        self._wall0 = 0.0
        self._sim0 = 0
        self.frames = 0
        self.firmware_ticks = 0

    # ------------------------------------------------------------------------------ set-up

    def pty_path(self, robot_id: str) -> str:
        """Serial device the ground station opens for this car's radio (e.g. /dev/pts/7)."""
        if robot_id not in self.ptys:
            raise BadInput(f"no radio pty for robot {robot_id!r}; robots: {', '.join(self.ptys) or 'none'}")
        return self.ptys[robot_id].path

    @property
    def camera_latency(self) -> float | None:
        """A frame's capture -> delivery in s; None without a camera (camera=False)."""
        return None if self._camera is None else self._cam_latency_us * 1e-6

    @property
    def camera_intrinsics(self) -> Any:
        """The virtual camera's true intrinsics (a CameraModel), for the tracker."""
        if self._camera is None:
            raise BadInput("this orchestrator has no camera (camera=False)")
        return self._camera.intrinsics

    def on_frame(self, callback: FrameCallback, ahead: FrameCallback | None = None) -> None:
        """Call `callback(frame, t)` with every camera frame (uint8 image, t = capture time in sim
        seconds); it is called `camera_latency` after the capture, like a real camera's delay.

        `ahead(frame, t)`, if given, runs in the camera thread right after the frame is rendered,
        before `callback` gets it: work on the frame alone (the tracker) then overlaps the physics
        and firmware ticks of the latency instead of stalling the loop at the delivery. It must
        not touch the rig, and `callback` must not publish anything `ahead` has not finished."""
        if self._camera is None:
            raise BadInput("this orchestrator has no camera (camera=False); frames cannot be delivered")
        self._frame_cbs.append(callback)
        if ahead is not None:
            self._frame_ahead.append(ahead)

    def every(self, period: float, callback: Callable[[float], Any]) -> None:
        """Call `callback(t)` every `period` sim seconds, in lockstep (e.g. an in-process ground station)."""
        if period <= 0:
            raise BadInput(f"period must be > 0 s, got {period}")
        p = int(round(period * 1e6))
        self._periodic.append([p, self.clock.now_us(), callback])

    def start(self) -> Orchestrator:
        """Start every firmware process (waits for each hello)."""
        if self._started:
            return self
        for rid, fw in self.firmware.items():
            fw.start()
            self._next_tick[rid] = self.clock.now_us()
        self._started = True
        self._wall0, self._sim0 = time.perf_counter(), self.clock.now_us()
        return self

    # ------------------------------------------------------------------------------ running

    def run_for(self, seconds: float) -> None:
        self.step_until(self.clock.now() + seconds)

    def step_until(self, t: float) -> None:
        """Advance the whole rig until sim time `t` (seconds)."""
        if not self._started:
            self.start()
        target = int(round(t * 1e6))
        world, radios, ptys, fws = self.world, self.radios, self.ptys, self.firmware
        dt_us = self._dt_us
        dt = dt_us * 1e-6
        while self.clock.now_us() < target:
            now = self.clock.now_us()
            ts = now * 1e-6
            if now >= self._next_radio:
                self._next_radio = now + self._radio_us
                for rid, pty in ptys.items():
                    up = pty.read()
                    if up:
                        radios[rid].to_car(up, ts)
                    down = radios[rid].deliver_to_ground(ts)
                    if down:
                        pty.write(down)
            due = [rid for rid in fws if now >= self._next_tick[rid]]
            frame_due = self._camera is not None and now >= self._frame_index * self.camera_period_us
            if due:
                # every due firmware computes its tick at once (own process, own core) while the
                # camera frame is captured here; results are applied in robot order: deterministic
                if self._ahead:
                    results = self._collect_ahead(now, due)
                    inputs = []
                else:
                    inputs = [(rid, world.sensors(rid), radios[rid].deliver_to_car(ts)) for rid in due]
                if not inputs:
                    pass
                elif len(due) == 1 and not frame_due:
                    rid, sens, rx = inputs[0]
                    results = [fws[rid].tick(now, sens, rx)]
                elif all(hasattr(fws[rid], "tick_send") for rid in due):
                    for rid, sens, rx in inputs:      # split exchanges: no thread hand-offs
                        fws[rid].tick_send(now, sens, rx)
                    if frame_due:
                        frame_due = False
                        self._capture(now)
                    results = [fws[rid].tick_recv() for rid in due]
                else:
                    futs = [self._pool.submit(fws[rid].tick, now, sens, rx) for rid, sens, rx in inputs]
                    if frame_due:
                        frame_due = False
                        self._capture(now)
                    results = [f.result() for f in futs]
                for rid, (act, tx) in zip(due, results, strict=True):
                    self._next_tick[rid] += fws[rid].tick_us
                    self.firmware_ticks += 1
                    self.actuators[rid] = act
                    world.set_command(rid, act.get("speed", 0.0), act.get("steer", 0.0), act.get("hook", 0))
                    if tx:
                        radios[rid].to_ground(tx, ts)
            if frame_due:
                self._capture(now)
            if self._frame_due(now) and not (self.defer_frames and _running(self._pending_frame[2])):
                self._deliver()
            for job in self._periodic:
                if now >= job[1]:
                    job[1] += job[0]
                    job[2](ts)
            world.step(dt)
            self._last_substep_us = now
            self.clock.set_us(now + dt_us)
            if self.realtime:
                self._pace()

    def send_ahead(self) -> bool:
        """Start the firmware ticks due at this instant now, so the firmware computes them while the
        ground station runs its cycle at the same instant (two processes, two cores); step_until
        collects them. Exact, not an approximation: a tick's inputs are the physics sensors and the
        radio bytes that arrived by now, and nothing the ground station does at this instant can
        change either (its bytes take at least one byte time on the air). Skipped (False) when a
        due car has radio bytes to take (a command in the very last tick of a run would then start
        a script base lockstep never starts), or a firmware has no tick_send(). The caller must not
        move the world before the next step_until (fault injection that blocks wheels or reboots
        cars: do not use this)."""
        if not self._started or self._ahead:
            return False
        now = self.clock.now_us()
        fws = self.firmware
        due = [rid for rid in fws if now >= self._next_tick[rid]]
        ts = now * 1e-6
        if not due or not all(hasattr(fws[rid], "tick_send") for rid in due) \
                or any(self.radios[rid].has_for_car(ts) for rid in due):
            return False
        for rid in due:                       # robot order, as step_until takes the sensors
            fws[rid].tick_send(now, self.world.sensors(rid), b"")
            self._ahead[rid] = now
        return True

    def _collect_ahead(self, now: int, due: list[str]) -> list[tuple[dict, bytes]]:
        """The answers to send_ahead()'s ticks, in `due` order (the same cars at the same instant)."""
        ahead, self._ahead = self._ahead, {}
        if sorted(ahead) != sorted(due) or any(t != now for t in ahead.values()):
            raise RuntimeError(f"ticks sent ahead for {ahead} but due now ({now} us): {due}; the rig was "
                               "changed between send_ahead() and step_until()")
        return [self.firmware[rid].tick_recv() for rid in due]

    def _capture(self, now: int) -> None:
        """Snapshot the poses now; render in the camera thread (OpenCV and the physics both release
        the GIL, so they overlap) and deliver `camera_latency` later, always at that sim time."""
        if self._pending_frame is not None:
            self._deliver()
        self._frame_index += 1
        w = self.world
        poses = w.poses()
        extras = {"chains": {rid: w.chain(rid) for rid in w.cars}}
        if self._cam_latency_us == 0:
            self._pending_frame = (now, now * 1e-6, self._render(poses, extras, now * 1e-6))
            self._deliver()
            return
        fut = self._cam_pool.submit(self._render, poses, extras, now * 1e-6)
        self._pending_frame = (now + self._cam_latency_us, now * 1e-6, fut)

    def _render(self, poses: dict, extras: dict, t_cap: float) -> np.ndarray:
        """Render one frame and run the `ahead` work on it (in the camera thread, one frame at a time)."""
        frame = self._camera.render(poses, extras)
        for work in self._frame_ahead:
            work(frame, t_cap)
        return frame

    def deliver_due(self) -> None:
        """Deliver the pending frame if its delivery time has come (waiting for the camera thread).

        With `defer_frames`, a frame whose tracking is still running at its delivery time is handed
        over here instead, when the ground station reads its poses: exact, because that read is the
        first thing that can see it, and the camera thread gets the physics and firmware of one more
        cycle (the wait at the delivery was most of a camera trial's stalls). "Has come" keeps the
        step loop's rule: a substep at or after the delivery time has run (so a frame due exactly at
        the end of an advance is seen one cycle later, as without deferral)."""
        if self._frame_due(self._last_substep_us):
            self._deliver()

    def _frame_due(self, substep_us: int) -> bool:
        """The one delivery rule: a frame is due once a substep at or after its delivery time runs."""
        return self._pending_frame is not None and substep_us >= self._pending_frame[0]

    def _deliver(self) -> None:
        _, t_cap, frame = self._pending_frame
        self._pending_frame = None
        if not isinstance(frame, np.ndarray):
            frame = frame.result()
        self.frames += 1
        for cb in self._frame_cbs:
            cb(frame, t_cap)

    def _pace(self) -> None:
        ahead = (self.clock.now_us() - self._sim0) * 1e-6 / self.rate - (time.perf_counter() - self._wall0)
        if ahead > 0.002:
            time.sleep(ahead)
        elif ahead < -0.25:              # fell far behind (a slow step or a pause): re-anchor, no burst
            self._wall0, self._sim0 = time.perf_counter(), self.clock.now_us()

    # ------------------------------------------------------------------------------ control

    def reboot(self, robot_id: str) -> dict:
        """Power-cycle a car's firmware (kill + restart, same data dir); motors stop while it boots."""
        if robot_id not in self.firmware:
            raise BadInput(f"unknown robot id {robot_id!r}; known: {', '.join(self.firmware)}")
        self.world.set_command(robot_id, 0.0, 0.0, 0)
        if robot_id in self._ahead:           # a tick sent ahead dies with the process
            del self._ahead[robot_id]
        hello = self.firmware[robot_id].reboot()
        self._next_tick[robot_id] = self.clock.now_us()
        return hello

    def sysid(self, robot_id: str) -> int:
        return self.sysids[robot_id]

    def close(self) -> None:
        for fw in self.firmware.values():
            try:
                fw.close()
            except Exception:       # noqa: BLE001 - closing must go on for the other cars
                pass
        self._pool.shutdown(wait=True)
        self._cam_pool.shutdown(wait=True)
        for pty in self.ptys.values():
            pty.close()
        self.ptys = {}
        if self._own_dir:
            shutil.rmtree(self.data_dir, ignore_errors=True)

    def __enter__(self) -> Orchestrator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def _running(frame: Any) -> bool:
    """A frame future still rendering/tracking (an image or a finished future is not)."""
    return not isinstance(frame, np.ndarray) and not frame.done()

"""The throughput paths of the lockstep loop give the same run as the plain one (issue 20 item 5):
firmware ticks sent ahead of the ground-station cycle, split tick exchanges, and the tracker run
in the camera thread ahead of the frame's delivery."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from hil_fakefw import factory
from hil_mavlink import decoded_messages
from hil_recipes import scenario
from pymavlink import mavutil

from groundstation.runtime.poses import TrackerPoses
from hil.orchestrator import Orchestrator
from hil.radio import RadioParams


def _lockstep_run(ahead: bool) -> tuple:
    """1.5 s of two real cars driven like the runtime drives them: 20 ms cycles, the ground station
    writing heartbeats and commands between them; with `ahead` the next ticks start before each cycle."""
    import serial

    sc = scenario([("r1", (-1.0, 0.5, 0.0)), ("r2", (-1.0, -0.5, 0.0))], [])
    sent = {True: 0, False: 0}
    with Orchestrator(sc, seed=5, camera=False, radio_params=RadioParams(loss=0.05, jitter=0.003)) as o:
        ports = {rid: serial.Serial(o.pty_path(rid), 57600, timeout=0) for rid in ("r1", "r2")}
        gcs = {rid: mavutil.mavlink.MAVLink(p, srcSystem=255) for rid, p in ports.items()}
        got = {rid: b"" for rid in ports}
        acts = []
        try:
            for k in range(75):
                for i, (rid, mav) in enumerate(gcs.items()):
                    if k % 5 == i:
                        mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                    if k % 7 == i:        # long enough to still be on the air at the next cycle
                        mav.command_long_send(o.sysid(rid), 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                              0, 1, 0, 0, 0, 0, 0, 0)
                o.step_until((k + 1) * 0.02)
                if ahead:
                    sent[o.send_ahead()] += 1
                acts.append({rid: dict(a) for rid, a in o.actuators.items()})
                for rid, p in ports.items():
                    got[rid] += p.read(100000)
        finally:
            for p in ports.values():
                p.close()
        return o.world.state_digest(), acts, {rid: decoded_messages(b) for rid, b in got.items()}, sent


@pytest.mark.micropython
def test_ticks_sent_ahead_of_the_cycle_give_the_same_run(micropython):
    plain, ahead = _lockstep_run(False), _lockstep_run(True)
    assert ahead[3][True] > 10 and ahead[3][False] > 5    # both paths taken (bytes due: not sent ahead)
    assert ahead[0] == plain[0]                            # identical physics
    assert ahead[1] == plain[1]                            # identical actuator commands after every cycle
    for rid in ("r1", "r2"):
        assert len(plain[2][rid]) > 20 and ahead[2][rid] == plain[2][rid]   # the same telemetry


def test_send_ahead_needs_split_ticks_and_a_collection_at_the_same_instant():
    sc = scenario([("r1", (-1.0, 0.5, 0.0))], [])
    with Orchestrator(sc, seed=1, camera=False, firmware_factory=factory()) as o:
        o.run_for(0.02)
        assert o.send_ahead() is False                     # the test double has only tick()


class _Tracker:
    """Records its calls; its 'state' names the frame it was computed from."""

    def __init__(self) -> None:
        self.calls: list[tuple[float, str]] = []

    def update(self, image: np.ndarray, t: float):
        self.calls.append((t, threading.current_thread().name))
        pose = (float(image[0, 0]), t, 0.0)

        class _State:
            entities: dict = {}

            @staticmethod
            def poses() -> dict:
                return {"o1": pose}

        return _State()


def test_tracking_ahead_publishes_what_tracking_at_delivery_would():
    frames = [(np.full((4, 4), i, np.uint8), 0.1 * i) for i in range(6)]
    drops = {0.2, 0.4}
    plain, ahead = TrackerPoses(_Tracker(), lambda t: t not in drops), TrackerPoses(_Tracker(), lambda t: t not in drops)
    out = {}
    for src, early in ((plain, False), (ahead, True)):
        seen = []
        for img, t in frames:
            if early:
                src.track(img, t)
            src.frame(img, t)
            seen.append(src.read(t))
        out[early] = seen
    assert [(s.poses, s.captured, s.new) for s in out[True]] == [(s.poses, s.captured, s.new) for s in out[False]]
    assert ahead.tracker.calls == plain.tracker.calls and len(plain.tracker.calls) == 4   # once a frame, drops skipped
    assert ahead.frames == plain.frames == 4


def test_frame_work_runs_in_the_camera_thread_before_delivery():
    sc = scenario([("r1", (-1.0, 0.5, 0.0))], [("o1", (0.5, 0.0, 0.0), "cylinder")])
    events = []
    with Orchestrator(sc, seed=2, camera=True, camera_hz=10.0, firmware_factory=factory()) as o:
        o.on_frame(lambda img, t: events.append(("deliver", t, id(img), o.clock.now())),
                   ahead=lambda img, t: events.append(("ahead", t, id(img), threading.current_thread().name)))
        o.run_for(0.55)
    ahead = [e for e in events if e[0] == "ahead"]
    delivered = [e for e in events if e[0] == "deliver"]
    assert len(delivered) == 6 and len(ahead) == 6
    for a, d in zip(ahead, delivered, strict=True):
        assert a[1] == d[1] and a[2] == d[2]               # the same frame object and capture time
        assert a[3].startswith("hil-cam")
        assert events.index(a) < events.index(d)
        assert d[3] == pytest.approx(d[1] + 0.02)          # still delivered after the camera latency


def _frames_seen_per_cycle(defer: bool) -> list[list[float]]:
    """Capture times delivered by the end of each 20 ms cycle, the camera thread slower than the
    camera latency (so a deferred frame is still being tracked when it falls due)."""
    sc = scenario([("r1", (-1.0, 0.5, 0.0))], [("o1", (0.5, 0.0, 0.0), "cylinder")])
    seen: list[float] = []
    per_cycle = []
    with Orchestrator(sc, seed=2, camera=True, camera_hz=10.0, firmware_factory=factory()) as o:
        o.on_frame(lambda img, t: seen.append(t), ahead=lambda img, t: time.sleep(0.03))
        o.defer_frames = defer
        for k in range(40):
            o.step_until((k + 1) * 0.02)
            o.deliver_due()                      # what LockstepTrackerPoses.read does first
            per_cycle.append(list(seen))
    return per_cycle


def test_deferred_frames_are_seen_at_the_same_cycle_as_frames_delivered_in_the_step_loop():
    plain, deferred = _frames_seen_per_cycle(False), _frames_seen_per_cycle(True)
    assert deferred == plain and len(plain[-1]) == 8
    first = {t: next(k for k, s in enumerate(plain) if t in s) for t in plain[-1]}
    assert all(round((k + 1) * 0.02 - t, 3) == 0.04 for t, k in first.items())   # captured t, seen at t + 2 cycles

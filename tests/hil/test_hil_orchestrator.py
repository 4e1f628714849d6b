"""Lockstep orchestrator: timing of ticks/frames/clock, determinism, reboot, real-time pacing,
and the real firmware under MicroPython reachable through the radio pty with pymavlink."""

from __future__ import annotations

import hashlib
import time

import pytest
from hil_fakefw import factory
from hil_mavlink import decoded_messages
from hil_recipes import scenario
from pymavlink import mavutil

from groundstation.errors import BadInput
from hil.orchestrator import Orchestrator
from hil.radio import RadioParams


def two_cars():
    return scenario([("r1", (-1.0, 0.5, 0.0)), ("r2", (-1.0, -0.5, 0.0))],
                    [("o1", (0.5, 0.0, 0.0), "cylinder")])


def test_lockstep_ticks_frames_and_clock_advance_together():
    fws: list = []
    frames: list = []
    with Orchestrator(two_cars(), seed=3, camera=True, firmware_factory=factory(fws)) as o:
        o.on_frame(lambda img, t: frames.append((t, img.shape, o.clock.now())))
        seen: list[float] = []
        o.every(0.1, lambda t: seen.append(t))
        o.run_for(1.0)
        assert o.clock.now() == pytest.approx(1.0)
        assert o.world.time == pytest.approx(1.0)
        assert [len(f.ticks) for f in fws] == [100, 100]
        assert fws[0].ticks[:3] == [0, 10000, 20000]
        assert len(frames) == 30 and frames[1][0] == pytest.approx(1 / 30, abs=1e-3)
        assert all(seen_at - t == pytest.approx(0.02) for t, _, seen_at in frames)   # camera latency
        assert len(seen) == 10
        assert fws[0].sensors[-1]["odo"] > 0.3           # the actuator commands moved the car
        assert o.world.poses()["r1"][0] > -0.6
        assert o.pty_path("r1").startswith("/dev/")
        with pytest.raises(BadInput):
            o.pty_path("r9")
    assert all(f.closed for f in fws)


def run_twice(seed):
    o = Orchestrator(two_cars(), seed=seed, camera=True,
                     radio_params=RadioParams(loss=0.2, jitter=0.003), firmware_factory=factory())
    digest = hashlib.sha256()
    o.on_frame(lambda img, t: digest.update(img.tobytes()))
    try:
        o.run_for(2.0)
        return o.world.state_digest(), o.world.trail("r1"), digest.hexdigest()
    finally:
        o.close()


def test_same_seed_same_run():
    a, b = run_twice(11), run_twice(11)
    assert a == b


def test_radio_bytes_flow_between_pty_and_firmware_and_reboot_restarts():
    fws: list = []
    with Orchestrator(two_cars(), seed=1, camera=False, firmware_factory=factory(fws)) as o:
        import serial

        with serial.Serial(o.pty_path("r2"), 57600, timeout=0.5) as port:
            port.write(b"ping-r2")
            port.flush()
            time.sleep(0.05)
            o.run_for(0.2)
            assert fws[1].rx == b"ping-r2" and fws[0].rx == b""
            o.run_for(0.1)                      # the echo goes back over the radio
            assert port.read(7) == b"ping-r2"
        assert o.reboot("r1")["hello"] == "tailbot" and fws[0].boots == 2
        with pytest.raises(BadInput):
            o.reboot("nope")


def test_realtime_mode_paces_to_the_wall_clock():
    with Orchestrator(two_cars(), seed=1, camera=False, realtime=True, firmware_factory=factory()) as o:
        t0 = time.perf_counter()
        o.run_for(0.3)
        assert time.perf_counter() - t0 >= 0.27


@pytest.mark.micropython
def test_real_firmware_talks_mavlink_through_the_radio_pty(micropython):
    sc = scenario([("r1", (-1.0, 0.5, 0.0))], [])
    with Orchestrator(sc, seed=1, camera=False, python="micropython") as o:
        m = mavutil.mavlink_connection(o.pty_path("r1"), baud=57600, source_system=255)
        try:
            seen = {}
            for _ in range(30):
                o.run_for(0.1)
                while (msg := m.recv_match(blocking=False)) is not None:
                    seen.setdefault(msg.get_type(), msg)
                if "HEARTBEAT" in seen:
                    break
            hb = seen["HEARTBEAT"]
            assert hb.get_srcSystem() == 1 and hb.type == mavutil.mavlink.MAV_TYPE_GROUND_ROVER
            m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = None
            for _ in range(20):
                o.run_for(0.1)
                while (msg := m.recv_match(blocking=False)) is not None:
                    if msg.get_type() == "COMMAND_ACK":
                        ack = msg
                if ack:
                    break
            assert ack is not None and ack.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM
        finally:
            m.close()


@pytest.mark.micropython
def test_real_firmware_run_is_deterministic_for_a_seed(micropython):
    import serial

    def once():
        sc = scenario([("r1", (-1.0, 0.5, 0.0)), ("r2", (-1.0, -0.5, 0.0))], [])
        with Orchestrator(sc, seed=4, camera=False, radio_params=RadioParams(loss=0.1)) as o:
            ports = {rid: serial.Serial(o.pty_path(rid), 57600, timeout=0) for rid in ("r1", "r2")}
            got = {rid: b"" for rid in ports}
            for _ in range(15):
                o.run_for(0.1)
                for rid, p in ports.items():
                    got[rid] += p.read(100000)
            time.sleep(0.05)
            for rid, p in ports.items():
                got[rid] += p.read(100000)
                p.close()
            return got, o.world.state_digest()

    a, b = once(), once()
    assert a[1] == b[1]                                            # identical physics
    for rid, sysid in (("r1", 1), ("r2", 2)):
        ma, mb = decoded_messages(a[0][rid]), decoded_messages(b[0][rid])
        assert len(ma) > 10 and {m[1] for m in ma if m[0] == "HEARTBEAT"} == {sysid}   # each car as its sysid
        assert ma == mb                                            # the same bytes, loss pattern included

"""Firmware guarantees under faults, on the real firmware (MicroPython) tick by tick:
exactly-once script execution across retransmissions and reboots, failsafe stops on heartbeat
loss, pose loss and geofence breach, and bounded output when the link is flooded."""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest
from rel_helpers import Rig, journal, line_script

from protocol import messages as M

FS_TIMEOUT = 1.0          # FS_GCS_TIMEOUT and FS_POSE_TIMEOUT defaults (firmware/README.md)
TICK = 0.01


@pytest.fixture
def rig(tmp_path: Path, micropython: str):
    r = Rig(tmp_path / "car")
    r.run(0.3)
    yield r
    r.close()


def _running(r: Rig, sid: int, x: float = 3.0) -> None:
    assert r.arm()
    assert r.upload(line_script(sid, x)) == M.MAV_MISSION_ACCEPTED
    r.start(sid)
    r.run(0.6)
    assert r.speeds[-1][1] > 0.2, "script did not start moving"


def _stop_time(r: Rig, t0: float) -> float | None:
    for t, v in r.speeds:
        if t >= t0 and v == 0.0:
            return t - t0
    return None


def test_retransmitted_start_runs_once(rig: Rig) -> None:
    _running(rig, 7)
    t = rig.now
    for conf in (1, 2, 3):                    # a GCS resending the start after lost ACKs
        rig.start(7, confirmation=conf)
        rig.run(0.2)
    assert rig.acks(M.TAILBOT_CMD_SCRIPT_START, t) == [M.MAV_RESULT_ACCEPTED] * 3
    assert journal(rig.fw.data_dir) == {7: 1}
    logs = rig.since(0, "TAILBOT_EXEC_LOG")
    assert logs and all(m.fields["runs"] == 1 for m in logs if m.fields["script_id"] == 7)


def test_script_cut_by_reboot_never_runs_again(rig: Rig) -> None:
    _running(rig, 11)
    rig.fw.reboot()                           # power cycle mid-script
    t = rig.now
    fault = rig.run_until(lambda m: m.name == "TAILBOT_FAULT", 2.0)
    assert fault is not None and fault.fields["code"] == M.TAILBOT_FAULT_REBOOT
    assert all(v == 0.0 for tt, v in rig.speeds if tt >= t), "car moved after the reboot"
    assert rig.arm()
    assert rig.upload(line_script(11, 3.0)) != M.MAV_MISSION_ACCEPTED, "a script that ran was accepted again"
    t = rig.now
    rig.start(11)
    rig.run(0.5)
    assert rig.acks(M.TAILBOT_CMD_SCRIPT_START, t) and rig.acks(M.TAILBOT_CMD_SCRIPT_START, t)[0] != 0
    assert all(v == 0.0 for tt, v in rig.speeds if tt >= t)
    assert journal(rig.fw.data_dir) == {11: 1}
    # a fresh id still works after the reboot: the car is usable, not bricked
    _running(rig, 12)
    assert journal(rig.fw.data_dir) == {11: 1, 12: 1}


def test_heartbeat_loss_stops_within_failsafe_time(rig: Rig) -> None:
    _running(rig, 21)
    rig.heartbeat = False
    t0 = rig.now
    rig.run(FS_TIMEOUT + 0.5)
    dt = _stop_time(rig, t0)
    assert dt is not None and dt <= FS_TIMEOUT + 0.2 + TICK, f"stopped after {dt} s"
    st = [m for m in rig.since(t0, "TAILBOT_SCRIPT_STATUS") if m.fields["script_id"] == 21]
    assert st[-1].fields["state"] == M.TAILBOT_SCRIPT_FAILED
    hb = rig.since(t0, "HEARTBEAT")[-1]
    assert hb.fields["custom_mode"] == M.TAILBOT_MODE_FAILSAFE
    rig.heartbeat = True                      # link back: no motion until a new start
    t1 = rig.now
    rig.run(1.5)
    assert all(v == 0.0 for tt, v in rig.speeds if tt >= t1)


def test_pose_loss_stops_within_failsafe_time(rig: Rig) -> None:
    _running(rig, 31)
    rig.poses = False
    t0 = rig.now
    rig.run(FS_TIMEOUT + 0.5)
    dt = _stop_time(rig, t0)
    assert dt is not None and dt <= FS_TIMEOUT + 0.1 + TICK, f"stopped after {dt} s"
    codes = [m.fields["code"] for m in rig.since(t0, "TAILBOT_FAULT")]
    assert M.TAILBOT_FAULT_POSE_LOST in codes


def test_geofence_breach_stops(tmp_path: Path, micropython: str) -> None:
    r = Rig(tmp_path / "car", pose=(2.3, 0.0, 0.0))     # fence half-width 2.59 m
    try:
        r.run(0.3)
        assert r.arm()
        assert r.upload(line_script(41, 4.0, speed=0.5)) == M.MAV_MISSION_ACCEPTED
        r.start(41)
        r.run(2.0)
        x = r.world.cars[1].x
        assert r.speeds[-1][1] == 0.0
        assert x < 2.59 + 0.15, f"car drove {x - 2.59:.2f} m past the fence"
        texts = [m.fields["text"] for m in r.since(0, "STATUSTEXT")]
        assert any(b"geofence" in t for t in texts)
    finally:
        r.close()


def test_flood_is_bounded_and_car_recovers(rig: Rig) -> None:
    """3 s of back-to-back junk at the radio's full rate (57600 baud = 576 bytes per 10 ms tick):
    bad commands (each denied with a STATUSTEXT), parameter-list requests and random bytes."""
    rng = random.Random(5)
    frames = []
    for i in range(1200):
        r = rng.random()
        if r < 0.5:
            frames.append(rig.gcs.pack("COMMAND_LONG", target_system=1, target_component=1, command=400,
                                       confirmation=i % 256, param1=math.nan))
        elif r < 0.7:
            frames.append(rig.gcs.pack("PARAM_REQUEST_LIST", target_system=1, target_component=1))
        else:
            frames.append(bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 80))))
    blob = b"".join(frames)
    t0 = rig.now
    for k in range(0, len(blob), 576):
        rig.rx.append(blob[k:k + 576])
        rig.tick()
    flood_ticks = len(range(0, len(blob), 576))
    rig.run(3.0)
    during = rig.tx_per_tick[-(flood_ticks + 300):-300]
    after = rig.tx_per_tick[-100:]
    assert max(during) < 2000, f"{max(during)} bytes out in one tick during the flood"
    assert sum(after) / len(after) < 150, "output still backed up 2 s after the flood"
    texts = rig.since(t0, "STATUSTEXT")
    assert len(texts) <= (flood_ticks + 300) + 10, "more than one STATUSTEXT per tick"
    assert rig.since(rig.now - 1.5, "HEARTBEAT"), "car stopped sending heartbeats after the flood"
    assert rig.arm(), "car does not accept commands after the flood"
    assert all(v == 0.0 for _, v in rig.speeds)


def test_final_status_is_repeated_for_a_lossy_link(rig: Rig) -> None:
    """The outcome of a script must reach the GCS even if the one on-change status frame is lost."""
    assert rig.arm()
    assert rig.upload(line_script(51, 0.3, speed=0.4)) == M.MAV_MISSION_ACCEPTED
    rig.start(51)
    done = rig.run_until(lambda m: m.name == "TAILBOT_SCRIPT_STATUS" and m.fields["state"] == M.TAILBOT_SCRIPT_DONE,
                         10.0)
    assert done is not None, "script did not finish"
    t = rig.now
    rig.run(3.05)
    again = [m for m in rig.since(t, "TAILBOT_SCRIPT_STATUS") if m.fields["script_id"] == 51]
    assert len(again) >= 3 and all(m.fields["state"] == M.TAILBOT_SCRIPT_DONE for m in again)

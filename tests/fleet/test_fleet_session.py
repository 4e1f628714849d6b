"""Sessions over TCP on 127.0.0.1 against a pymavlink fake car: heartbeats, params, uploads, commands."""

from __future__ import annotations

import pytest
from fleet_fakecar import FakeCar, drive, free_port
from fleet_fakecar import script_items as items

from groundstation.fleet.link import CarLink
from groundstation.fleet.session import PoseFeed, SessionConfig


@pytest.fixture
def pair(request):
    kw = getattr(request, "param", {})
    port = free_port()
    car = FakeCar(port, sysid=7, **kw)
    link = CarLink.open("r1", f"tcp:127.0.0.1:{port}")
    yield car, link
    link.close()
    car.close()


def test_heartbeats_both_ways_and_discovery(pair):
    car, link = pair
    t = drive([car, link], lambda: link.session.health.heartbeats >= 3)
    assert link.session.target == (7, 1)          # adopted from the car's heartbeat
    assert link.session.connected and not link.session.lost
    assert car.gcs_heartbeats >= 2                  # GCS heartbeat at 1 Hz
    assert car.gcs_heartbeats <= t + 2


def test_param_sync_reads_all_despite_loss_and_verifies_sets():
    port = free_port()
    car = FakeCar(port, drop_out={"PARAM_VALUE": 0.3}, seed=3)
    link = CarLink.open("r1", f"tcp:127.0.0.1:{port}", sysid=7)
    try:
        op = link.session.fetch_params(0.0)
        drive([car, link], lambda: op.done)
        assert op.ok, op.error
        assert car.dropped.get("out:PARAM_VALUE", 0) > 0           # the loss was real
        assert car.received.get("PARAM_REQUEST_READ", 0) > 0         # and gaps were re-read by index
        got = {k: round(p.value, 4) for k, p in link.session.params.params.items()}
        assert got == {k: round(v, 4) for k, v in car.params.items()}
        t = 20.0
        ok = link.session.set_param(t, "SPD_DRAG", 0.55)
        drive([car, link], lambda: ok.done, t0=t)
        assert ok.ok and abs(car.params["SPD_DRAG"] - 0.55) < 1e-6
        bad = link.session.set_param(t + 10, "SPD_DRAG", 9.0)      # out of range: car keeps 0.55
        drive([car, link], lambda: bad.done, t0=t + 10)
        assert not bad.ok and "kept SPD_DRAG=0.55" in bad.error
    finally:
        link.close()
        car.close()


def test_upload_with_retries_under_lossy_link_then_start_once():
    port = free_port()
    car = FakeCar(port, seed=5, drop_in={"MISSION_ITEM_INT": 0.3}, drop_first={"MISSION_COUNT": 2},
                  drop_out={"MISSION_REQUEST_INT": 0.2, "MISSION_ACK": 0.3, "COMMAND_ACK": 0.5})
    link = CarLink.open("r1", f"tcp:127.0.0.1:{port}", sysid=7)
    s = link.session
    try:
        script = items(101, n=8)
        up = s.upload(0.0, 101, script)
        drive([car, link], lambda: up.done)
        assert up.ok, up.error
        assert car.dropped["in:MISSION_COUNT"] == 2 and up.retries >= 2    # GCS-side resends with back-off
        assert car.dropped.get("in:MISSION_ITEM_INT", 0) > 0 and up.sends > len(script) + 3
        assert [int(m.command) for m in car.mission] == [it["command"] for it in script]
        assert [m.x for m in car.mission] == [it["x"] for it in script]
        assert s.upload(5.0, 101, script) is up                     # same id: no second upload
        counts = car.received.get("MISSION_COUNT", 0)
        st = s.start(6.0, 101)
        assert s.start(6.1, 101) is st                              # never started twice by accident
        drive([car, link], lambda: st.done, t0=6.0)
        assert st.ok and car.runs == {101: 1}
        drive([car, link], lambda: s.progress is not None and s.progress.state == 3, t0=8.0)
        assert car.received.get("MISSION_COUNT", 0) == counts
        with pytest.raises(ValueError, match="already used"):
            s.upload(20.0, 101, items(101, n=2))
    finally:
        link.close()
        car.close()


def test_upload_gives_up_after_attempts_when_car_never_answers():
    port = free_port()
    car = FakeCar(port, drop_in={"MISSION_COUNT": 1.0})
    cfg = SessionConfig()
    link = CarLink.open("r1", f"tcp:127.0.0.1:{port}", sysid=7, config=cfg)
    try:
        up = link.session.upload(0.0, 5, items(5))
        t = drive([car, link], lambda: up.done, limit=40)
        assert not up.ok and "timed out" in up.error
        assert up.sends == cfg.mission_retry.attempts
        # back-off: 0.5 + 1 + 2 + 4 + 4 + 4 s, not 6 sends in 3 s
        assert 14.0 <= t <= 16.5
    finally:
        link.close()
        car.close()


def test_lost_link_detection_and_restore(pair):
    car, link = pair
    drive([car, link], lambda: link.session.connected)
    car.silent = True
    heard = link.session.health.last_heard
    t = drive([car, link], lambda: link.session.lost, t0=1.0)
    assert 3.0 < t - heard <= 3.02                                  # lost right after the 3 s timeout
    kinds = [e.kind for e in link.session.drain_events()]
    assert "link_lost" in kinds
    car.silent = False
    drive([car, link], lambda: not link.session.lost, t0=t)
    assert "link_restored" in [e.kind for e in link.session.drain_events()]


def test_pose_feedback_rate_and_commands(pair):
    car, link = pair
    s = link.session
    drive([car, link], lambda: s.connected)
    for t in [i * 0.01 for i in range(200)]:
        s.set_pose(0, PoseFeed(1.0, 2.0, 0.5, at=10.0 + t))
        s.set_pose(1, PoseFeed(-1.0, 0.5, 0.0, stopped=True, at=10.0 + t))
        link.poll(10.0 + t)
        car.poll(10.0 + t)
    drive([car, link], lambda: len(car.poses) >= 40, t0=12.0, limit=0.5)
    own = [p for p in car.poses if p.entity == 0]
    obj = [p for p in car.poses if p.entity == 1]
    assert 18 <= len(own) <= 22 and len(obj) == len(own)           # 10 Hz over 2 s
    assert abs(own[-1].x - 1.0) < 1e-6 and obj[-1].flags == 3
    arm = s.arm(13.0)
    t = drive([car, link], lambda: arm.done, t0=13.0)
    assert arm.ok and car.armed
    stop = s.emergency_stop(t)
    drive([car, link], lambda: stop.done, t0=t)
    assert stop.ok and car.estopped and not car.armed


def test_session_over_a_pty_serial_link():
    from fleet_fakecar import PtyCarEnd

    end = PtyCarEnd(sysid=9)
    car = FakeCar(0, sysid=9, conn=end, drop_in={"MISSION_ITEM_INT": 0.2}, seed=2)
    link = CarLink.open("r1", end.path, baud=115200)
    try:
        drive([car, link], lambda: link.session.health.heartbeats >= 2)
        assert link.session.target == (9, 1)
        up = link.session.upload(3.0, 9001, items(9001, n=5))
        drive([car, link], lambda: up.done, t0=3.0)
        assert up.ok and car.loaded_id == 9001
    finally:
        link.close()
        car.close()


def test_session_over_udp():
    port = free_port()
    from pymavlink import mavutil

    from groundstation.fleet.link import dialect_name

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=6, source_component=1,
                                      dialect=dialect_name())
    car = FakeCar(0, sysid=6, conn=conn)
    link = CarLink.open("r1", f"udpout:127.0.0.1:{port}", sysid=6)
    try:
        drive([car, link], lambda: link.session.health.heartbeats >= 2)
        op = link.session.fetch_params(3.0)
        drive([car, link], lambda: op.done, t0=3.0)
        assert op.ok and len(link.session.params.params) == len(car.params)
    finally:
        link.close()
        car.close()


@pytest.mark.parametrize("drop_out", [{"MISSION_ACK": 1.0},
                                      {"MISSION_ACK": 0.6, "TAILBOT_SCRIPT_STATUS": 1.0}])
def test_lost_final_ack_does_not_fail_an_accepted_upload(drop_out):
    port = free_port()
    car = FakeCar(port, seed=4, drop_out=drop_out)
    link = CarLink.open("r1", f"tcp:127.0.0.1:{port}", sysid=7)
    try:
        up = link.session.upload(0.0, 31, items(31, n=3))
        drive([car, link], lambda: up.done, limit=40)
        assert up.ok, up.error
        assert car.dropped["out:MISSION_ACK"] >= 1 and car.loaded_id == 31
        assert link.session.mission.loaded == 31
    finally:
        link.close()
        car.close()


def test_emergency_stop_cancels_queued_commands_and_refused_start_can_be_retried():
    from groundstation.fleet.session import CarSession

    s = CarSession("r1", (3, 1))
    s.mission.loaded = 12
    arm = s.arm(0.0)
    start = s.start(0.0, 12)
    stop = s.emergency_stop(0.1)
    assert arm.state == start.state == "failed" and "emergency stop" in start.error
    out = [o for o in s.poll(0.1) if o.name == "COMMAND_LONG"]
    assert [o.fields["command"] for o in out][-1] == 185
    s.receive(0.2, "COMMAND_ACK", 3, 1, {"command": 185, "result": 0})
    assert stop.ok
    assert s.start(0.3, 12) is start                 # cancelled locally: unknown to the car, not resent
    s2 = CarSession("r2", (4, 1))
    s2.mission.loaded = 13
    first = s2.start(0.0, 13)
    s2.poll(0.0)
    s2.receive(0.1, "COMMAND_ACK", 4, 1, {"command": 31050, "result": 2})   # denied: not armed
    assert first.state == "failed" and s2.start(0.2, 13) is not first
    retry = s2.start(0.2, 13)
    assert s2.start(0.3, 13) is retry


def test_heartbeat_rate_keeps_five_per_car_failsafe_window():
    from groundstation.fleet.session import CarSession

    s = CarSession("r1", (3, 1))

    def beats(t0: float, t1: float) -> int:
        n, t = 0, t0
        while t < t1 - 1e-9:
            n += sum(o.name == "HEARTBEAT" for o in s.poll(t))
            t += 0.01
        return n

    assert beats(0.0, 10.0) == 10                                   # 1 Hz when idle, failsafe unknown
    s.receive(10.0, "PARAM_VALUE", 3, 1, {"param_id": "FS_GCS_TIMEOUT", "param_value": 1.0, "param_type": 9,
                                          "param_count": 1, "param_index": 0})
    assert 49 <= beats(10.0, 20.0) <= 51                            # 5 per 1 s window


def test_the_firmware_heap_report_is_an_event_of_its_own():
    from groundstation.fleet.session import CarSession, parse_heap

    assert parse_heap("heap 48213 peak 51200 free 80123") == {"live": 48213, "peak": 51200, "free": 80123}
    assert parse_heap("heap low") is None and parse_heap("script 4 done") is None
    s = CarSession("r1", (1, 1))
    s.receive(1.0, "STATUSTEXT", 1, 1, {"severity": 7, "text": b"heap 48213 peak 51200 free 80123\x00\x00"})
    s.receive(2.0, "STATUSTEXT", 1, 1, {"severity": 6, "text": b"armed"})
    ev = s.drain_events()
    assert [(e.kind, e.data.get("peak")) for e in ev] == [("heap", 51200), ("statustext", None)]
    assert s.heap == {"live": 48213, "peak": 51200, "free": 80123}

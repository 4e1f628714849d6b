"""Faults given while the rig runs (`tailbot sim serve --fault-stdin`): one car's outage, GCS heartbeats
dropped (and nothing else), and the command grammar with its errors."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from groundstation.errors import BadInput
from hil.faults import FaultInjector, FaultPlan, Window, parse_command, plan_from_args, plan_from_table
from hil.radio import HeartbeatDrop, RadioLink, RadioParams
from protocol import codec


def frames() -> tuple[bytes, bytes, bytes]:
    k = codec.Packer(255, 190, None)
    hb = bytes(k.pack("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4))
    st = bytes(k.pack("STATUSTEXT", severity=6, text=b"hello"))
    cmd = bytes(k.pack("COMMAND_LONG", target_system=1, target_component=1, command=400, confirmation=0,
                       param1=1.0, param2=0, param3=0, param4=0, param5=0, param6=0, param7=0))
    return hb, st, cmd


def test_heartbeats_are_dropped_in_the_window_and_everything_else_passes():
    hb, st, cmd = frames()
    f = HeartbeatDrop()
    f.add(10.0, 2.0)
    stream = hb + st + hb + cmd + b"\x01\x02"          # stray bytes pass as they are
    assert f(stream, 5.0) == stream                     # outside the window: untouched
    assert f(stream, 10.5) == st + cmd + b"\x01\x02" and f.dropped == 2
    cut = len(hb) + 5                                    # a frame split across two reads waits for its rest
    whole = hb + st
    assert f(whole[:cut], 11.0) == b"" and f(whole[cut:], 11.01) == st
    tail = st[:4]                                        # a partial frame held at the window's end goes out then
    assert f(tail, 11.9) == b"" and f(st[4:] + hb, 12.5) == st + hb


def test_one_cars_outage_and_a_heartbeat_drop_through_the_injector():
    radios = {c: RadioLink(RadioParams(latency=0.0, jitter=0.0), seed=i) for i, c in enumerate(("r1", "r2"))}
    orch = SimpleNamespace(radios=radios, world=SimpleNamespace(cars={"r1": None, "r2": None}))
    notes: list[str] = []
    inj = FaultInjector(FaultPlan(), orch, notify=notes.append)
    inj.command("link-outage r2 3", 20.0)
    for r in radios.values():
        r.to_car(b"x" * 10, 21.0)
        r.to_ground(b"y" * 10, 21.0)
    assert radios["r1"].deliver_to_car(21.1) == b"x" * 10 and radios["r1"].deliver_to_ground(21.1) == b"y" * 10
    assert radios["r2"].deliver_to_car(21.1) == b"" and radios["r2"].deliver_to_ground(21.1) == b""
    radios["r2"].to_car(b"z", 23.5)                     # after the 3 s: through again
    assert radios["r2"].deliver_to_car(23.6) == b"z"
    hb, st, _ = frames()
    inj.command("gcs-heartbeat-drop 2", 30.0)
    for r in radios.values():
        r.to_car(hb + st, 30.5)
        assert r.deliver_to_car(30.6) == st
    assert any("radio outage of r2 at 20 s for 3 s" in n for n in notes), notes
    assert inj.stats()["heartbeats_dropped"] == 2


def test_commands_name_the_problem():
    assert parse_command("reboot r1", 5.0).reboots[0].t == 5.0
    assert parse_command("link-outage 2", 5.0).link_outages == (Window(5.0, 2.0),)
    assert parse_command("camera-dropout 2.5", 1.0).camera_outages == (Window(1.0, 2.5),)
    assert parse_command("stall r2 4", 1.0).stalls[0].duration == 4.0
    for bad in ("", "explode r1", "link-outage r1 soon", "stall r1 -1", "gcs-heartbeat-drop"):
        with pytest.raises(BadInput, match="fault command"):
            parse_command(bad, 0.0)
    orch = SimpleNamespace(radios={}, world=SimpleNamespace(cars={"r1": None}))
    with pytest.raises(BadInput, match="unknown car 'r9'"):
        FaultInjector(FaultPlan(), orch).command("reboot r9", 0.0)


def test_scheduled_forms_of_the_new_faults():
    p = plan_from_args(car_link_outage=["r2@40:3"], gcs_heartbeat_drop=["40:2"])
    assert p.car_outages[0].car == "r2" and p.heartbeat_drops == (Window(40.0, 2.0),)
    t = plan_from_table({"car_link_outages": ["r1@5:1"], "gcs_heartbeat_drops": [[6.0, 1.5]]})
    assert t.car_outages[0].t == 5.0 and t.heartbeat_drops == (Window(6.0, 1.5),)
    assert "GCS heartbeats dropped at 6 s for 1.5 s" in t.describe()

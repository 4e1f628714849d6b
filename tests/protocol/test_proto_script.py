"""Motion scripts <-> MISSION_ITEM_INT: exact round trips (also through pymavlink) and validation."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import codec, messages, script
from protocol.script import Script, Segment


def sample() -> Script:
    return Script(4242, [
        Segment("LINE", 0.25, messages.TAILBOT_END_DISTANCE, 12.0, 0.0, 1.2345, -0.6789),
        Segment(script.ARC, -0.15, messages.TAILBOT_END_OBJECT_STOPPED, 20.0, 1.5708, 0.5, 0.5),
        Segment(script.WIND, 0.1, messages.TAILBOT_END_HOOKED, 30.0, 2.0, 0.3, 0.2, 0.25),
        Segment(script.DOCK, 0.1, messages.TAILBOT_END_DOCKED, 15.0, 1.0, -1.0, 1.0, 3.0),
        Segment(script.HOLD, 0.0, messages.TAILBOT_END_TIME, 2.0),
        Segment(script.HOOK, 1.0, messages.TAILBOT_END_TIME, 1.0),
    ], target=40, role=messages.TAILBOT_ROLE_ANCHOR)


def test_items_layout():
    items = script.to_mission_items(sample(), target_system=3, target_component=1)
    h = items[0]
    assert h["command"] == messages.TAILBOT_SEG_HEADER == 31020
    assert (h["param1"], h["param2"], h["param3"], h["param4"]) == (4242.0, 6.0, 40.0, 1.0)
    line = items[1]
    assert line["command"] == 31000 and line["x"] == 12345 and line["y"] == -6789
    assert line["frame"] == messages.MAV_FRAME_LOCAL_NED and line["mission_type"] == 0
    assert [it["seq"] for it in items] == list(range(7))
    assert all(it["target_system"] == 3 for it in items)
    assert script.from_mission_items(items) == sample()


def test_round_trip_through_pymavlink_both_ways(mav_mod):
    s = sample()
    k = codec.Packer(255, 190)
    frames = b"".join(k.pack("MISSION_ITEM_INT", **it) for it in script.to_mission_items(s))
    mav = mav_mod.MAVLink(None)
    got = [m.to_dict() for m in mav.parse_buffer(frames)]
    assert script.from_mission_items(got) == s
    # pymavlink-encoded items -> our parser -> Script
    tx = mav_mod.MAVLink(None, srcSystem=255, srcComponent=190)
    data = b"".join(bytes(mav_mod.MAVLink_mission_item_int_message(**it).pack(tx)) for it in script.to_mission_items(s))
    p = codec.Parser()
    p.feed(data)
    items = []
    while (m := p.get()) is not None:
        items.append(m.fields)
    assert script.from_mission_items(reversed(items)) == s  # any order


@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(speed=st.floats(0.01, 5) | st.floats(-5, -0.01), timeout=st.floats(0.01, 3600), arg=st.floats(-20, 20),
       x=st.floats(-1000, 1000), y=st.floats(-1000, 1000), z=st.floats(0.01, 100),
       sid=st.integers(0, script.MAX_SCRIPT_ID), end=st.integers(0, 6))
def test_round_trip_is_exact(speed, timeout, arg, x, y, z, sid, end):
    segs = [Segment(script.WIND, speed, end, timeout, arg, x, y, z),
            Segment(script.LINE, speed, end, timeout, abs(arg), x, y)]
    s = Script(sid, segs)
    back = script.from_mission_items(script.to_mission_items(s))
    assert back == s
    assert abs(back.segments[0].x - x) <= 0.5e-4 + 1e-9 and abs(back.segments[0].speed - speed) < 1e-6


@pytest.mark.parametrize("make,reason", [
    (lambda: Segment("JUMP"), "unknown segment kind"),
    (lambda: Segment(12345), "unknown segment command"),
    (lambda: Segment("LINE", math.nan, 0, 1.0), "finite"),
    (lambda: Segment("LINE", 9.0, 0, 1.0), "speed must be in"),
    (lambda: Segment("LINE", 0.2, 7, 1.0), "end condition"),
    (lambda: Segment("LINE", 0.2, 0, 0.0), "timeout"),
    (lambda: Segment("LINE", 0.2, 0, 1.0, x=math.inf), "finite"),
    (lambda: Segment("LINE", 0.2, 0, 1.0, x=5000.0), "x must be in"),
    (lambda: Segment("LINE", 0.0, 0, 1.0), "non-zero speed"),
    (lambda: Segment("HOLD", 0.1, 6, 1.0), "HOLD speed must be 0"),
    (lambda: Segment("HOOK", 0.5, 6, 1.0), "HOOK param1"),
    (lambda: Segment("ARC", 0.1, 0, 1.0, 0.0), "sweep must be non-zero"),
    (lambda: Segment("WIND", 0.1, 4, 1.0, 2.0, z=0.0), "radius"),
    (lambda: Segment("DOCK", 0.1, 2, 1.0, 1.0, z=0.5), "partner sysid"),
    (lambda: Segment("PAIR", 0.1, 0, 1.0, 0.0), "leader sysid"),
    (lambda: Segment("LINE", "fast", 0, 1.0), "must be a number"),
    (lambda: Script(-1, [Segment("HOLD", 0, 6, 1.0)]), "script id"),
    (lambda: Script(2 ** 24, [Segment("HOLD", 0, 6, 1.0)]), "script id"),
    (lambda: Script(1, []), "1..255 segments"),
    (lambda: Script(1, [Segment("HOLD", 0, 6, 1.0)], role=4), "role"),
    (lambda: Script(1, ["LINE"]), "not a Segment"),
])
def test_validation_errors(make, reason):
    with pytest.raises(ValueError, match=reason):
        make()


def test_from_items_rejects_bad_missions():
    items = script.to_mission_items(sample())
    with pytest.raises(ValueError, match="empty mission"):
        script.from_mission_items([])
    with pytest.raises(ValueError, match="seq 3 missing"):
        script.from_mission_items([it for it in items if it["seq"] != 3])
    with pytest.raises(ValueError, match="header says 6 segments but 5"):
        script.from_mission_items(items[:6])
    bad = [dict(it) for it in items]
    bad[0]["command"] = 16
    with pytest.raises(ValueError, match="item 0 must be TAILBOT_SEG_HEADER"):
        script.from_mission_items(bad)
    bad = [dict(it) for it in items]
    bad[2]["frame"] = 0
    with pytest.raises(ValueError, match="MAV_FRAME_LOCAL_NED"):
        script.from_mission_items(bad)
    bad = [dict(it) for it in items]
    bad[1]["param1"] = 7.0
    with pytest.raises(ValueError, match="item 1: LINE speed"):
        script.from_mission_items(bad)
    bad = [dict(it) for it in items]
    bad[0]["param1"] = 1.5
    with pytest.raises(ValueError, match="script id must be an integer"):
        script.from_mission_items(bad)


def test_item_at_a_time_helpers_match_the_whole_list_path():
    """What the car uses instead of keeping the items: header_of / segment_of on arrival, mission_item
    to rebuild an item for a download; same values and same validation as from_mission_items."""
    s = sample()
    items = script.to_mission_items(s, target_system=3, target_component=1)
    assert script.header_of(items[0]) == (4242, 6, 40, messages.TAILBOT_ROLE_ANCHOR)
    segs = [script.segment_of(it) for it in items[1:]]
    assert Script(4242, segs, target=40, role=messages.TAILBOT_ROLE_ANCHOR) == s
    for seq, it in enumerate(items):
        assert script.mission_item(s, seq, 3, 1) == it
    bad = dict(items[2], param1=99.0)
    with pytest.raises(ValueError, match="item 2: .*speed"):
        script.segment_of(bad)
    with pytest.raises(ValueError, match="must be TAILBOT_SEG_HEADER"):
        script.header_of(items[1])
    with pytest.raises(ValueError, match="frame"):
        script.segment_of(dict(items[1], frame=6))

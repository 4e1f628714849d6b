"""Parser/packer behaviour beyond the cross-tests: chunking, resync, unknown ids, MAVLink 1,
length checks, counters and packer errors."""

from __future__ import annotations

import random

import pytest

from protocol import codec, messages


def pose(k: codec.Packer, i: int) -> bytes:
    return k.pack("TAILBOT_POSE", time_usec=i, x=0.5 * i, y=-1.0, theta=0.25, entity=1, flags=1)


def drain(p: codec.Parser) -> list[codec.Message]:
    out = []
    while (m := p.get()) is not None:
        out.append(m)
    return out


def test_byte_by_byte_and_large_feeds():
    k = codec.Packer(4, 1)
    frames = [pose(k, i) for i in range(200)]
    data = b"".join(frames)
    p = codec.Parser()
    for b in data:
        p.feed(bytes([b]))
    got = drain(p)
    assert [m.fields["time_usec"] for m in got] == list(range(200))
    p2 = codec.Parser()
    p2.feed(memoryview(bytearray(data)))  # larger than the internal buffer, as a memoryview
    assert len(drain(p2)) == 200 and p2.stats["frames_ok"] == 200 and p2.stats["dropped_bytes"] == 0


def test_resync_after_garbage_and_counts_dropped_bytes():
    k = codec.Packer(4, 1)
    rng = random.Random(5)
    garbage = bytes(rng.randrange(256) for _ in range(300)).replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x01")
    stream = garbage + pose(k, 1) + b"\xfd\x05\x00" + pose(k, 2) + garbage[:17] + pose(k, 3)
    p = codec.Parser()
    for i in range(0, len(stream), 7):
        p.feed(stream[i:i + 7])
    assert [m.fields["time_usec"] for m in drain(p)] == [1, 2, 3]
    assert p.stats["dropped_bytes"] == 300 + 3 + 17


def test_bad_crc_counted_and_next_frame_kept():
    k = codec.Packer(4, 1)
    bad = bytearray(pose(k, 1))
    bad[-1] ^= 0x55
    p = codec.Parser()
    p.feed(bytes(bad) + pose(k, 2))
    assert [m.fields["time_usec"] for m in drain(p)] == [2]
    assert p.stats["bad_crc"] == 1


def test_unknown_msgid_skipped_whole(mav_mod):
    mav = mav_mod.MAVLink(None, srcSystem=2, srcComponent=1)
    unknown = bytes(mav_mod.MAVLink_manual_control_message(1, 10, 20, 30, 40, 0).pack(mav))  # not in messages.py
    assert mav_mod.MAVLINK_MSG_ID_MANUAL_CONTROL not in messages.MESSAGES
    k = codec.Packer(4, 1)
    p = codec.Parser()
    p.feed(unknown + pose(k, 1) + unknown)
    assert [m.name for m in drain(p)] == ["TAILBOT_POSE"]
    assert p.stats["unknown_msgid"] == 2 and p.stats["dropped_bytes"] == 0


def test_mavlink1_frames_parsed(mav_mod):
    mav = mav_mod.MAVLink(None, srcSystem=9, srcComponent=3)
    v1 = bytes(mav_mod.MAVLink_heartbeat_message(10, 0, 81, 2, 4, 3).pack(mav, force_mavlink1=True))
    assert v1[0] == 0xFE
    ss = mav_mod.MAVLink_sys_status_message(
        onboard_control_sensors_present=1, onboard_control_sensors_enabled=2, onboard_control_sensors_health=3,
        load=4, voltage_battery=5, current_battery=-6, battery_remaining=-13, drop_rate_comm=7, errors_comm=8,
        errors_count1=9, errors_count2=10, errors_count3=11, errors_count4=12)
    full = bytes(ss.pack(mav, force_mavlink1=True))
    # A MAVLink 1 sender that predates the extension fields sends only the 31 base bytes.
    body = bytes([31]) + full[2:6 + 31]
    crc = codec.crc_x25(bytes([messages.MESSAGES[1][1]]), codec.crc_x25(body))
    v1b = b"\xfe" + body + bytes([crc & 0xFF, crc >> 8])
    p = codec.Parser()
    p.feed(v1 + v1b)
    hb, ss = drain(p)
    assert hb.fields["base_mode"] == 81 and hb.fields["custom_mode"] == 2 and hb.sysid == 9
    assert ss.fields["battery_remaining"] == -13 and ss.fields["onboard_control_sensors_health_extended"] == 0
    assert p.stats["mavlink1"] == 2 and p.stats["frames_ok"] == 2
    strict = codec.Parser(signing=codec.Signing(bytes(32)))
    strict.feed(v1)
    assert strict.get() is None and strict.stats["unsigned_rejected"] == 1


def test_overlong_payload_is_bad_length():
    # A valid CRC over a payload longer than the message can be: a malformed sender.
    buf = bytearray(b"\xfd\x0c\x00\x00\x00\x01\x01\x00\x00\x00" + bytes(range(1, 13)))  # HEARTBEAT is 9 bytes
    crc = codec.crc_x25(buf[1:])
    crc = codec.crc_x25(bytes([messages.MESSAGES[0][1]]), crc)
    buf += bytes([crc & 0xFF, crc >> 8])
    p = codec.Parser()
    p.feed(bytes(buf) + codec.Packer(1, 1).pack("HEARTBEAT", type=2))
    got = drain(p)
    assert [m.fields["type"] for m in got] == [2]
    assert p.stats["bad_length"] == 1


def test_unknown_incompat_flag_skipped():
    f = bytearray(codec.Packer(1, 1).pack("HEARTBEAT", type=2))
    f[2] = 0x02
    p = codec.Parser()
    p.feed(bytes(f))
    assert p.get() is None and p.stats["frames_ok"] == 0


def test_signed_frame_without_signing_is_parsed_unverified():
    k = codec.Packer(1, 1, signing=codec.Signing(bytes(32), link_id=5))
    p = codec.Parser()
    p.feed(k.pack("HEARTBEAT", type=2))
    m = p.get()
    assert m is not None and not m.signed and m.link_id == 5


def test_crc_matches_known_vector():
    # CRC-16/MCRF4XX check value for "123456789" is 0x6F91.
    assert codec.crc_x25(b"123456789") == 0x6F91
    buf = bytearray(b"\x00123456789")
    assert codec._frame_crc(buf, 1, 10, 0x33) == codec._frame_crc_bytes(buf, 1, 10, 0x33) \
        == codec.crc_x25(b"\x33", 0x6F91)


def test_packer_errors_name_the_problem():
    k = codec.Packer(1, 1)
    with pytest.raises(ValueError, match="unknown message 'NOPE'"):
        k.pack("NOPE")
    with pytest.raises(ValueError, match="HEARTBEAT has no field 'typo'"):
        k.pack("HEARTBEAT", typo=1)
    with pytest.raises(ValueError, match="q takes at most 4 values"):
        k.pack("ATT_POS_MOCAP", q=(1, 2, 3, 4, 5))
    with pytest.raises(ValueError, match="cannot pack HEARTBEAT"):
        k.pack("HEARTBEAT", type=300)
    with pytest.raises(ValueError, match="32 bytes"):
        codec.Signing(b"short")
    with pytest.raises(ValueError, match="sysid"):
        codec.Packer(256, 0)


def test_seq_wraps_and_text_truncates():
    k = codec.Packer(1, 1)
    k.seq = 255
    a = k.pack("STATUSTEXT", severity=6, text="x" * 80)
    b = k.pack("STATUSTEXT", severity=6, text=b"ok")
    p = codec.Parser()
    p.feed(a + b)
    m1, m2 = drain(p)
    assert (m1.seq, m2.seq) == (255, 0)
    assert m1.fields["text"] == b"x" * 50 and m2.fields["text"] == b"ok"


def test_stats_has_documented_keys():
    assert set(codec.Parser().stats) == {"frames_ok", "bad_crc", "bad_signature", "replay", "unsigned_rejected",
                                         "dropped_bytes", "unknown_msgid", "mavlink1", "bad_length"}


def test_replay_protection_is_per_link_sysid_compid():
    key = bytes(range(32))
    rx = codec.Parser(signing=codec.Signing(key, clock_us=lambda: 10**15))
    frames = [codec.Packer(s, c, signing=codec.Signing(key, link_id=lk, clock_us=lambda: 10**15)).pack("HEARTBEAT")
              for lk, s, c in ((0, 1, 1), (1, 1, 1), (0, 2, 1), (0, 1, 2))]
    for f in frames:  # same timestamp, different streams: all fresh
        rx.feed(f)
    assert rx.pending() == 4 and rx.stats["replay"] == 0
    rx.feed(frames[2])
    assert rx.pending() == 4 and rx.stats["replay"] == 1


def test_default_clock_is_mavlink_epoch():
    import time

    us = codec._default_clock_us()
    assert abs(us / 1e6 - (time.time() - 1420070400)) < 5

"""Cross-tests against pymavlink (generated tailbot dialect), both directions, every message in
protocol/messages.py: random values, truncated payloads, signing, replays and wrong keys."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from proto_helpers import expected, fields_strategy, pm_fields, pm_message

from protocol import codec, messages

MSGIDS = sorted(messages.MESSAGES)
KEY = bytes(range(32))
T0_US = 600_000_000_000_000  # about 19 years after the MAVLink epoch
SETTINGS = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def pm_decode(mav, frame: bytes) -> list:
    mav.robust_parsing = True  # bad frames come back as BAD_DATA instead of raising
    out = mav.parse_buffer(frame) or []
    return [m for m in out if m.get_type() != "BAD_DATA"]


@pytest.mark.parametrize("msgid", MSGIDS, ids=[messages.MESSAGES[i][0] for i in MSGIDS])
def test_both_directions(mav_mod, msgid):
    name = messages.MESSAGES[msgid][0]

    @SETTINGS
    @given(fields=fields_strategy(msgid), seq=st.integers(0, 255), sysid=st.integers(1, 255),
           compid=st.integers(0, 255), chunk=st.integers(1, 40))
    def check(fields, seq, sysid, compid, chunk):
        # pymavlink -> codec
        mav = mav_mod.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        mav.seq = seq
        frame = bytes(pm_message(mav_mod, msgid, fields).pack(mav))
        p = codec.Parser()
        for i in range(0, len(frame), chunk):
            p.feed(frame[i:i + chunk])
        m = p.get()
        assert m is not None, p.stats
        assert p.get() is None
        assert (m.msgid, m.name, m.sysid, m.compid, m.seq, m.signed) == (msgid, name, sysid, compid, seq, False)
        want = expected(msgid, fields)
        assert m.fields == want
        # codec -> pymavlink: byte-identical frames (same zero truncation), and pymavlink decodes them
        k = codec.Packer(sysid, compid)
        k.seq = seq
        ours = k.pack(name, **fields)
        assert ours == frame
        back = pm_decode(mav_mod.MAVLink(None), ours)
        assert len(back) == 1 and back[0].get_msgId() == msgid
        assert pm_fields(back[0], msgid) == want
        h = back[0].get_header()
        assert (h.srcSystem, h.srcComponent, h.seq) == (sysid, compid, seq)

    check()


@pytest.mark.parametrize("msgid", MSGIDS, ids=[messages.MESSAGES[i][0] for i in MSGIDS])
def test_all_zero_payload_truncates_to_one_byte(mav_mod, msgid):
    name = messages.MESSAGES[msgid][0]
    fields = {"mavlink_version": 0} if name == "HEARTBEAT" else {}
    frame = codec.Packer(1, 1).pack(name, **fields)
    assert frame[1] == 1 and len(frame) == 13
    p = codec.Parser()
    p.feed(frame)
    m = p.get()
    assert m is not None and not any(any(v) if isinstance(v, tuple) else v for v in m.fields.values())
    assert len(pm_decode(mav_mod.MAVLink(None), frame)) == 1


def test_truncated_extension_fields_pad(mav_mod):
    """SYS_STATUS with zero extensions: both sides truncate and pad identically."""
    f = {"onboard_control_sensors_present": 7, "load": 500, "voltage_battery": 12000, "current_battery": -1,
         "battery_remaining": 80}
    frame = codec.Packer(3, 1).pack("SYS_STATUS", **f)
    assert frame[1] < messages.MESSAGES[1][2]
    back = pm_decode(mav_mod.MAVLink(None), frame)[0]
    assert back.battery_remaining == 80 and back.onboard_control_sensors_health_extended == 0


def _pm_signed(mav_mod, key=KEY, link_id=0, sysid=7, compid=1, t_us=T0_US):
    mav = mav_mod.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = t_us // 10
    return mav


@SETTINGS
@given(fields=fields_strategy(53000), link_id=st.integers(0, 255))
def test_signed_pymavlink_to_codec(mav_mod, fields, link_id):
    mav = _pm_signed(mav_mod, link_id=link_id)
    frames = [bytes(pm_message(mav_mod, 53000, fields).pack(mav)) for _ in range(3)]
    sig = codec.Signing(KEY, clock_us=lambda: T0_US)
    p = codec.Parser(signing=sig)
    for f in frames:
        p.feed(f)
    got = [p.get() for _ in range(3)]
    assert all(m is not None and m.signed and m.link_id == link_id for m in got), p.stats
    assert got[0].fields == expected(53000, fields)
    # replay of an accepted frame, and a wrong key
    p.feed(frames[1])
    assert p.get() is None and p.stats["replay"] == 1
    bad = codec.Parser(signing=codec.Signing(bytes(32), clock_us=lambda: T0_US))
    bad.feed(frames[0])
    assert bad.get() is None and bad.stats["bad_signature"] == 1


@SETTINGS
@given(fields=fields_strategy(76), link_id=st.integers(0, 255))
def test_signed_codec_to_pymavlink(mav_mod, fields, link_id):
    k = codec.Packer(255, 190, signing=codec.Signing(KEY, link_id=link_id, clock_us=lambda: T0_US))
    frames = [k.pack("COMMAND_LONG", **fields) for _ in range(3)]
    rx = _pm_signed(mav_mod, sysid=1)
    got = [pm_decode(rx, f) for f in frames]
    assert all(len(g) == 1 and g[0]._signed and g[0]._link_id == link_id for g in got)
    assert pm_fields(got[0][0], 76) == expected(76, fields)
    assert pm_decode(rx, frames[2]) == []  # replay rejected by pymavlink
    assert pm_decode(_pm_signed(mav_mod, key=b"\x01" * 32, sysid=1), frames[0]) == []  # wrong key


def test_unsigned_policy(mav_mod):
    plain = codec.Packer(1, 1).pack("HEARTBEAT", type=10)
    strict = codec.Parser(signing=codec.Signing(KEY, accept_unsigned=False))
    strict.feed(plain)
    assert strict.get() is None and strict.stats["unsigned_rejected"] == 1
    lax = codec.Parser(signing=codec.Signing(KEY, accept_unsigned=True))
    lax.feed(plain)
    m = lax.get()
    assert m is not None and not m.signed
    only_hb = codec.Parser(signing=codec.Signing(KEY, accept_unsigned=lambda msgid: msgid == 0))
    only_hb.feed(plain + codec.Packer(1, 1).pack("COMMAND_LONG", command=400))
    assert only_hb.get().name == "HEARTBEAT" and only_hb.get() is None
    assert only_hb.stats["unsigned_rejected"] == 1
    # pymavlink with a key and no allow_unsigned_callback rejects our unsigned frames too
    assert pm_decode(_pm_signed(mav_mod), plain) == []


def test_old_timestamp_on_new_stream_rejected():
    old = codec.Packer(9, 1, signing=codec.Signing(KEY, clock_us=lambda: T0_US - 120_000_000))
    frame = old.pack("HEARTBEAT")
    p = codec.Parser(signing=codec.Signing(KEY, clock_us=lambda: T0_US))
    p.feed(frame)
    assert p.get() is None and p.stats["replay"] == 1


def test_signing_timestamp_monotonic_and_follows_peer():
    sig = codec.Signing(KEY, clock_us=lambda: 1000)
    a, b = sig.next_timestamp(), sig.next_timestamp()
    assert b == a + 1
    peer = codec.Packer(2, 1, signing=codec.Signing(KEY, clock_us=lambda: T0_US))
    p = codec.Parser(signing=sig)
    p.feed(peer.pack("HEARTBEAT"))
    assert p.get() is not None
    assert sig.next_timestamp() > T0_US // 10

"""protocol/codec.py, messages.py and script.py under the REAL MicroPython unix port, driven over
stdin/stdout (tests/protocol/mp_driver.py) and cross-checked against pymavlink in CPython."""

from __future__ import annotations

import random

import pytest
from proto_helpers import dec, enc, expected, pm_fields, pm_message, random_fields

from protocol import codec, messages, script

pytestmark = pytest.mark.micropython
MSGIDS = sorted(messages.MESSAGES)
KEY = bytes(range(7, 39))
T0_US = 600_000_000_000_000


def decoded(rep: dict) -> list[dict]:
    return [dict(m, fields={k: dec(v) for k, v in m["fields"].items()}) for m in rep["msgs"]]


def test_runs_under_micropython(mp):
    rep = mp(op="info")
    assert rep["impl"] == "micropython" and rep["n_messages"] == len(messages.MESSAGES)


@pytest.mark.parametrize("msgid", MSGIDS, ids=[messages.MESSAGES[i][0] for i in MSGIDS])
def test_every_message_both_directions(mp, mav_mod, msgid):
    rng = random.Random(msgid)
    name = messages.MESSAGES[msgid][0]
    frames, wants = [], []
    for i in range(12):
        f = random_fields(rng, msgid) if i else {}  # the first one is all zeros (1-byte payload)
        mav = mav_mod.MAVLink(None, srcSystem=rng.randrange(1, 256), srcComponent=rng.randrange(256))
        mav.seq = i
        if msgid == 0:
            f.setdefault("mavlink_version", 3)
        frames.append(bytes(pm_message(mav_mod, msgid, f).pack(mav)))
        wants.append((f, mav.srcSystem, mav.srcComponent, i))
    rep = mp(op="decode", new=True, hex=b"".join(frames).hex(), chunk=5)
    got = decoded(rep)
    assert len(got) == len(frames), rep["stats"]
    for m, (f, sysid, compid, seq), frame in zip(got, wants, frames, strict=True):
        assert (m["msgid"], m["name"], m["sysid"], m["compid"], m["seq"]) == (msgid, name, sysid, compid, seq)
        assert m["fields"] == expected(msgid, f)
        # MicroPython encodes the same values to the identical frame, which pymavlink decodes
        out = mp(op="encode", new=True, name=name, sysid=sysid, compid=compid, seq=seq,
                 fields={k: enc(v) for k, v in f.items()})
        ours = bytes.fromhex(out["hex"])
        assert ours == frame
        rx = mav_mod.MAVLink(None)
        back = rx.parse_buffer(ours)
        assert back and pm_fields(back[0], msgid) == expected(msgid, f)


def test_garbage_unknown_and_counters_under_micropython(mp, mav_mod):
    k = codec.Packer(3, 1)
    mav = mav_mod.MAVLink(None, srcSystem=2, srcComponent=1)
    unknown = bytes(mav_mod.MAVLink_manual_control_message(1, 10, 20, 30, 40, 0).pack(mav))
    bad = bytearray(k.pack("HEARTBEAT", type=1))
    bad[-2] ^= 1
    stream = (b"\x00\x11junk" + k.pack("HEARTBEAT", type=2) + unknown + bytes(bad)
              + k.pack("STATUSTEXT", severity=3, text="hi") + b"\xfd\x03")
    rep = mp(op="decode", new=True, hex=stream.hex(), chunk=3)
    got = decoded(rep)
    assert [m["name"] for m in got] == ["HEARTBEAT", "STATUSTEXT"]
    assert got[1]["fields"]["text"] == b"hi"
    s = rep["stats"]
    assert (s["frames_ok"], s["unknown_msgid"], s["bad_crc"]) == (2, 1, 1)
    assert s["dropped_bytes"] == 6 + len(bad)  # the junk and the whole corrupted frame


def test_signing_both_ways_under_micropython(mp, mav_mod):
    # pymavlink signs -> MicroPython verifies, rejects the replay and a wrong key
    tx = mav_mod.MAVLink(None, srcSystem=200, srcComponent=1)
    tx.signing.secret_key = KEY
    tx.signing.sign_outgoing = True
    tx.signing.link_id = 4
    tx.signing.timestamp = T0_US // 10
    f1 = bytes(tx.command_long_encode(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0).pack(tx))
    f2 = bytes(tx.command_long_encode(1, 1, 31050, 0, 77, 0, 0, 0, 0, 0, 0).pack(tx))
    unsigned = codec.Packer(200, 1).pack("COMMAND_LONG", command=400, param1=1)
    rep = mp(op="decode", new=True, hex=(f1 + f2 + f1 + unsigned).hex(), key=KEY.hex(), clock_us=T0_US)
    got = decoded(rep)
    assert [(m["fields"]["command"], m["signed"], m["link_id"]) for m in got] == [(400, True, 4), (31050, True, 4)]
    assert rep["stats"]["replay"] == 1 and rep["stats"]["unsigned_rejected"] == 1
    wrong = mp(op="decode", new=True, hex=f1.hex(), key=bytes(32).hex(), clock_us=T0_US)
    assert wrong["msgs"] == [] and wrong["stats"]["bad_signature"] == 1
    # MicroPython signs -> pymavlink verifies (and rejects the replay)
    frames = [bytes.fromhex(mp(op="encode", new=(i == 0), name="TAILBOT_POSE", sysid=9, compid=1, key=KEY.hex(),
                                link_id=6, clock_us=T0_US, fields={"x": enc(1.5), "entity": 0})["hex"])
              for i in range(2)]
    rx = mav_mod.MAVLink(None)
    rx.robust_parsing = True
    rx.signing.secret_key = KEY
    rx.signing.timestamp = T0_US // 10
    ok = [m for f in frames for m in (rx.parse_buffer(f) or []) if m.get_type() != "BAD_DATA"]
    assert [(m.x, m._signed, m._link_id) for m in ok] == [(1.5, True, 6)] * 2
    assert [m for m in (rx.parse_buffer(frames[0]) or []) if m.get_type() != "BAD_DATA"] == []


def test_script_under_micropython_matches_cpython(mp):
    segs = [["LINE", enc(0.25), 0, enc(12.0), enc(0.0), enc(1.2345), enc(-0.6789), enc(0.0)],
            [script.WIND, enc(0.1), 4, enc(30.0), enc(2.0), enc(0.3), enc(0.2), enc(0.25)]]
    rep = mp(op="script", script={"id": 99, "segments": segs, "target": 40, "role": 1})
    assert rep["same"] is True
    cp = script.to_mission_items(script.Script(99, [script.Segment(*[dec(x) for x in s]) for s in segs],
                                               target=40, role=1))
    assert [{k: dec(v) for k, v in it.items()} for it in rep["items"]] == cp
    back = mp(op="from_items", items=[{k: enc(v) for k, v in it.items()} for it in cp])
    assert (back["id"], back["n"], back["target"], back["role"]) == (99, 2, 40, 1)
    assert dec(back["segments"][0][5]) == 1.2345
    err = mp(op="script", script={"id": 1, "segments": [["LINE", enc(9.0), 0, enc(1.0), 0, 0, 0, 0]]})
    assert "speed must be in" in err["error"]
    err = mp(op="encode", new=True, name="HEARTBEAT", fields={"typo": 1})
    assert "no field 'typo'" in err["error"]


def test_no_allocation_per_byte_under_micropython(mp):
    rng = random.Random(3)
    garbage = bytes(rng.choice([b for b in range(256) if b not in (0xFD, 0xFE)]) for _ in range(20_000))
    k = codec.Packer(1, 1)
    frames = b"".join(k.pack("TAILBOT_POSE", time_usec=i, x=0.1 * i, entity=0, flags=1) for i in range(100))
    rep = mp(op="alloc", garbage=garbage.hex(), frames=frames.hex())
    assert rep["stats"]["dropped_bytes"] == 20_000 and rep["frames"] == 100
    # 20 feed() calls over 20 kB of noise: a few small objects per call, nothing per byte
    assert rep["garbage_alloc"] < 2_000, rep
    # per decoded frame: the Message, its field dict and the unpacked values only
    assert rep["frames_alloc"] / 100 < 1_200, rep

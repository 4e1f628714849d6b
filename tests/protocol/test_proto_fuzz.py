"""Fuzz: 10^5 random, bit-flipped and cut frames never raise out of the parser and never yield a
message that was not sent; signed links never accept a corrupted or replayed frame."""

from __future__ import annotations

import random

from hypothesis import given, settings
from hypothesis import strategies as st
from proto_helpers import random_fields

from protocol import codec, messages

MSGIDS = sorted(messages.MESSAGES)
KEY = bytes(range(100, 132))


def key(m) -> tuple:
    return (m.msgid, m.sysid, m.compid, m.seq, tuple(sorted(m.fields.items())))


def make_pool(rng: random.Random, n: int, signing=None) -> tuple[list[bytes], set]:
    frames, keys = [], set()
    for _ in range(n):
        msgid = rng.choice(MSGIDS)
        k = codec.Packer(rng.randrange(1, 256), rng.randrange(256), signing=signing)
        k.seq = rng.randrange(256)
        f = random_fields(rng, msgid)
        frame = k.pack(messages.MESSAGES[msgid][0], **f)
        p = codec.Parser()
        p.feed(frame)
        m = p.get()
        assert m is not None
        frames.append(frame)
        keys.add(key(m))
    return frames, keys


def corrupt(rng: random.Random, frame: bytes) -> bytes:
    b = bytearray(frame)
    for _ in range(rng.randint(1, 3)):
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
    return bytes(b)


def test_fuzz_1e5_frames_unsigned():
    rng = random.Random(20261213)
    pool, sent = make_pool(rng, 500)
    p = codec.Parser()
    n_units = 100_000
    valid = got = 0
    buf = bytearray()
    for u in range(n_units):
        r = rng.random()
        f = rng.choice(pool)
        if r < 0.5:
            buf += f
            valid += 1
        elif r < 0.8:
            buf += corrupt(rng, f)
        elif r < 0.9:
            buf += f[:rng.randrange(1, len(f))]
        else:
            buf += bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 40)))
        if len(buf) > 4000 or u == n_units - 1:
            i = 0
            while i < len(buf):
                step = rng.randrange(1, 300)
                p.feed(buf[i:i + step])
                i += step
                while (m := p.get()) is not None:
                    assert key(m) in sent, m
                    got += 1
            buf = bytearray()
    st_ = p.stats
    assert got == st_["frames_ok"]
    # Corruption and cut frames cost only themselves: nearly every intact frame survives.
    print("fuzz: units", n_units, "valid", valid, "decoded", got, st_)
    assert got >= 0.97 * valid, (got, valid, st_)
    assert st_["bad_crc"] > 10_000 and st_["dropped_bytes"] > 0


def test_fuzz_signed_link_rejects_corrupt_and_replayed():
    rng = random.Random(7)
    t = [10**15]
    sig_tx = codec.Signing(KEY, link_id=2, clock_us=lambda: t[0])
    rx = codec.Parser(signing=codec.Signing(KEY, clock_us=lambda: t[0]))
    accepted: dict = {}
    fresh = []
    for _ in range(20_000):
        r = rng.random()
        if r < 0.5 or not fresh:
            frame = make_pool(rng, 1, signing=sig_tx)[0][0]
            fresh.append(frame)
            data = frame
        elif r < 0.75:
            data = corrupt(rng, rng.choice(fresh))
        elif r < 0.9:
            data = rng.choice(fresh)  # replay
        else:
            data = bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 40)))
        rx.feed(data)
        while (m := rx.get()) is not None:
            assert m.signed and m.link_id == 2
            k = key(m)
            accepted[k] = accepted.get(k, 0) + 1
            assert accepted[k] == 1, "accepted twice: %r" % m
    stats = rx.stats
    assert len(accepted) == stats["frames_ok"] <= len(fresh)
    assert stats["replay"] > 1000 and stats["bad_crc"] + stats["bad_signature"] > 1000


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(data=st.binary(max_size=600), chunk=st.integers(1, 64), signed=st.booleans())
def test_arbitrary_bytes_never_raise(data, chunk, signed):
    p = codec.Parser(signing=codec.Signing(KEY, accept_unsigned=True) if signed else None)
    for i in range(0, len(data), chunk):
        p.feed(data[i:i + chunk])
    while p.get() is not None:
        pass
    s = p.stats
    assert s["dropped_bytes"] <= len(data)

"""Codec fuzzing at 10^6 frames (half valid, half mutated; fed in random-sized chunks): the
firmware's parser never raises, loses almost nothing but the mutated frames, and on a signed link
accepts no mutated, forged or replayed frame. The ground station's pymavlink parser gets the same
kind of stream (fewer frames: it is ~50x slower) and must never raise either."""

from __future__ import annotations

import random
import time

from rel_helpers import fuzz_codec, fuzz_pools

from groundstation.fleet.link import dialect_name


def test_codec_fuzz_1e6_frames_unsigned() -> None:
    t0 = time.perf_counter()
    r = fuzz_codec(1_000_000, seed=11)
    dt = time.perf_counter() - t0
    print(f"codec fuzz: 10^6 frames in {dt:.1f} s: {r}")
    assert r["decoded"] >= 0.99 * r["valid_sent"], r
    # a mutation passing CRC-16 is possible but rare; it must still be a well-formed message
    assert r["phantoms"] <= 1e-4 * (r["frames"] - r["valid_sent"]), r
    assert r["stats"]["bad_crc"] > 100_000 and r["stats"]["dropped_bytes"] > 0


def test_codec_fuzz_signed_link_accepts_nothing_unsent_or_twice() -> None:
    r = fuzz_codec(200_000, seed=12, signing_key=bytes(range(40, 72)))
    assert r["phantoms"] == 0, r
    assert r["decoded"] <= 400, "a frame was accepted twice (replay)"
    assert r["stats"]["replay"] > 50_000 and r["stats"]["bad_signature"] > 1000


def test_pymavlink_parser_never_raises_on_the_same_stream() -> None:
    from pymavlink import mavutil

    mavutil.set_dialect(dialect_name())
    mav = mavutil.mavlink.MAVLink(None)
    mav.robust_parsing = True                   # as mavutil connections set it
    valid, _keys, bad = fuzz_pools(13)
    rng = random.Random(13)
    good = bad_data = sent = 0
    for _ in range(200):
        picks = [rng.random() < 0.5 for _ in range(100)]
        sent += sum(picks)
        data = b"".join(rng.choice(valid) if v else rng.choice(bad) for v in picks)
        for m in mav.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                bad_data += 1
            else:
                good += 1
    print(f"pymavlink: {good} of {sent} valid frames decoded, {bad_data} BAD_DATA")
    # pymavlink resynchronises worse than our codec after a mutated frame (~74 % vs 99.8 % kept)
    assert good > 0.6 * sent and bad_data > 0

"""Simulated radio: baud limit, latency, loss, corruption, duplication, reordering, outages, pty."""

from __future__ import annotations

import time

import numpy as np
import pytest
import serial

from groundstation.errors import BadInput
from hil.radio import PtyEndpoint, RadioLink, RadioParams


def payload(n, seed=0):
    return np.random.default_rng(seed).integers(0, 256, n, dtype=np.uint8).tobytes()


def test_baud_rate_limits_bytes_per_ms_and_latency_delays_arrival():
    link = RadioLink(RadioParams(latency=0.010, jitter=0.0), seed=1)
    data = payload(2880)                         # half a second of air time at 57 600 baud
    link.to_car(data, 0.0)
    assert link.deliver_to_car(0.010) == b""     # first 64-byte packet needs 11.1 ms + 10 ms latency
    got = link.deliver_to_car(0.25)
    assert 0.45 * 2880 < len(got) < 0.52 * 2880
    got += link.deliver_to_car(0.499)
    assert len(got) < 2880
    got += link.deliver_to_car(0.511)
    assert got == data
    assert link.stats["to_car"]["overflow"] == 0


def test_packet_loss_rate_is_seeded():
    p = RadioParams(loss=0.3, jitter=0.0, buffer_bytes=1 << 20)
    outs = []
    for seed in (5, 5, 6):
        link = RadioLink(p, seed=seed)
        link.to_ground(payload(64 * 1000), 0.0)
        outs.append(link.deliver_to_ground(100.0))
    assert outs[0] == outs[1] != outs[2]
    frac = 1 - len(outs[0]) / 64000
    assert 0.25 < frac < 0.35
    assert len(outs[0]) % 64 == 0                # whole packets go


def test_burst_loss_drops_byte_runs():
    link = RadioLink(RadioParams(loss=0.1, loss_mode="burst", burst_bytes=8, jitter=0.0, buffer_bytes=1 << 20), 3)
    link.to_car(payload(64000), 0.0)
    out = link.deliver_to_car(100.0)
    assert 0.05 < 1 - len(out) / 64000 < 0.16
    assert len(out) % 64 != 0 or link.stats["to_car"]["lost"] % 64 != 0


def test_bit_flips_match_the_error_rate():
    data = payload(20000)
    link = RadioLink(RadioParams(bit_error_rate=1e-3, jitter=0.0, buffer_bytes=1 << 20), seed=2)
    link.to_car(data, 0.0)
    out = link.deliver_to_car(100.0)
    assert len(out) == len(data)
    flips = int(np.unpackbits(np.frombuffer(out, np.uint8) ^ np.frombuffer(data, np.uint8)).sum())
    assert 110 < flips < 220                     # expected 160
    assert link.stats["to_car"]["corrupted_bits"] == flips


def test_duplication_and_reordering():
    data = payload(64 * 50)
    dup = RadioLink(RadioParams(duplicate=1.0, jitter=0.0), seed=1)
    dup.to_car(data, 0.0)
    out = dup.deliver_to_car(10.0)
    assert len(out) == 2 * len(data)
    ro = RadioLink(RadioParams(reorder=0.3, jitter=0.0), seed=1)
    ro.to_car(data, 0.0)
    out = ro.deliver_to_car(10.0)
    assert out != data and sorted(out) == sorted(data)
    assert ro.stats["to_car"]["reordered"] > 0


def test_outage_blocks_traffic_then_link_recovers():
    link = RadioLink(RadioParams(outages=((1.0, 0.5),), jitter=0.0), seed=1)
    link.to_car(b"a" * 10, 0.9)
    link.to_car(b"b" * 10, 1.2)
    link.to_car(b"c" * 10, 1.6)
    assert link.deliver_to_car(2.0) == b"a" * 10 + b"c" * 10
    assert link.stats["to_car"]["outage"] == 10


def test_transmit_buffer_overflow_drops_the_excess():
    link = RadioLink(RadioParams(buffer_bytes=100, jitter=0.0), seed=1)
    link.to_ground(payload(1000), 0.0)
    assert len(link.deliver_to_ground(10.0)) == 100
    assert link.stats["to_ground"]["overflow"] == 900


def test_jitter_keeps_order():
    data = payload(64 * 40)
    link = RadioLink(RadioParams(jitter=0.02), seed=4)
    for k in range(40):
        link.to_car(data[64 * k:64 * (k + 1)], 0.05 * k)
    assert link.deliver_to_car(10.0) == data


def test_radio_options_from_table_and_bad_input():
    p = RadioParams.from_table({"baud": 115200, "loss": 0.1, "outages": [[3.0, 1.0]], "loss_mode": "burst"})
    assert p.baud == 115200 and p.outages == ((3.0, 1.0),) and p.loss_mode == "burst"
    with pytest.raises(BadInput, match="unknown option 'bauds'"):
        RadioParams.from_table({"bauds": 1})
    with pytest.raises(BadInput, match="probability"):
        RadioParams(loss=1.5).validate()
    with pytest.raises(BadInput, match="loss_mode"):
        RadioParams(loss_mode="random").validate()


def test_pty_endpoint_is_a_serial_port_for_the_ground_station():
    ep = PtyEndpoint()
    try:
        with serial.Serial(ep.path, 57600, timeout=1.0) as port:
            port.write(b"\xfe\x01hello")
            port.flush()
            got = b""
            t_end = time.monotonic() + 2.0
            while len(got) < 7 and time.monotonic() < t_end:
                got += ep.read()
                time.sleep(0.001)
            assert got == b"\xfe\x01hello"
            ep.write(bytes(range(256)))
            assert port.read(256) == bytes(range(256))
        assert ep.read() == b""                 # the port closed: no error, just nothing
    finally:
        ep.close()

"""Simulated telemetry radio (one per car) between the ground station and the firmware UART.

Driven by simulated time, seeded, so a run is reproducible: bytes written at time t are cut into
air packets (like a SiK radio), serialised at the baud rate (10 bits per byte), then delayed by
latency + jitter; packets may be lost (whole packets, or bursts of bytes), corrupted (bit flips),
duplicated or reordered, and nothing gets through during scheduled outages. The ground-station end
is a pty (`PtyEndpoint`) that pyserial / pymavlink open like a USB radio.
"""

from __future__ import annotations

import errno
import heapq
import math
import os
import tty
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from groundstation.errors import BadInput


@dataclass(frozen=True)
class RadioParams:
    """Link options; the scenario's `[hil.radio]` table overrides any of them."""

    baud: int = 57600                  # air/UART rate; bytes per second = baud / 10
    packet_bytes: int = 64             # bytes are sent in air packets of at most this size
    latency: float = 0.005             # s, fixed one-way delay after serialisation
    jitter: float = 0.002              # s, standard deviation of an extra |normal| delay per packet
    loss: float = 0.0                  # probability that an air packet is lost
    loss_mode: str = "packet"          # "packet" (drop whole packets) or "burst" (drop byte runs)
    burst_bytes: float = 8.0           # mean length of a lost byte run in "burst" mode
    bit_error_rate: float = 0.0        # probability per bit of a flip
    duplicate: float = 0.0             # probability an air packet arrives twice
    reorder: float = 0.0               # probability an air packet is held back behind the next
    reorder_delay: float = 0.02        # s, how long a reordered packet is held
    buffer_bytes: int = 4096           # transmit buffer; bytes beyond it are dropped (overflow)
    outages: tuple[tuple[float, float], ...] = ()   # (start s, duration s): nothing gets through

    def validate(self) -> RadioParams:
        if self.baud <= 0:
            raise BadInput(f"[hil.radio] baud = {self.baud} must be > 0 (e.g. 57600)")
        if self.packet_bytes < 1 or self.buffer_bytes < 1:
            raise BadInput("[hil.radio] packet_bytes and buffer_bytes must be >= 1")
        for name in ("loss", "bit_error_rate", "duplicate", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise BadInput(f"[hil.radio] {name} = {v} must be a probability in 0..1")
        for name in ("latency", "jitter", "reorder_delay"):
            if getattr(self, name) < 0 or not math.isfinite(getattr(self, name)):
                raise BadInput(f"[hil.radio] {name} must be a finite number of seconds >= 0")
        if self.loss_mode not in ("packet", "burst"):
            raise BadInput(f"[hil.radio] loss_mode = {self.loss_mode!r}; use \"packet\" or \"burst\"")
        if self.burst_bytes < 1:
            raise BadInput("[hil.radio] burst_bytes must be >= 1")
        for o in self.outages:
            if len(o) != 2 or o[1] < 0:
                raise BadInput(f"[hil.radio] outage {o!r} must be [start_s, duration_s] with duration >= 0")
        return self

    @classmethod
    def from_table(cls, table: dict[str, Any] | None) -> RadioParams:
        base = cls()
        if not table:
            return base
        if not isinstance(table, dict):
            raise BadInput("[hil.radio] must be a table of option = value")
        known = {f.name for f in fields(cls)}
        kw: dict[str, Any] = {}
        for k, v in table.items():
            if k not in known:
                raise BadInput(f"[hil.radio] unknown option {k!r}; known: {', '.join(sorted(known))}")
            if k == "outages":
                try:
                    v = tuple((float(a), float(b)) for a, b in v)
                except (TypeError, ValueError):
                    raise BadInput("[hil.radio] outages must be a list of [start_s, duration_s] pairs") from None
            elif k == "loss_mode":
                v = str(v)
            elif k in ("baud", "packet_bytes", "buffer_bytes"):
                if isinstance(v, bool) or not isinstance(v, int):
                    raise BadInput(f"[hil.radio] {k} must be an integer, got {v!r}")
            elif isinstance(v, bool) or not isinstance(v, (int, float)):
                raise BadInput(f"[hil.radio] {k} must be a number, got {v!r}")
            else:
                v = float(v)
            kw[k] = v
        return replace(base, **kw).validate()


class _Direction:
    """One direction of the link: serialiser, channel effects and the arrival queue."""

    def __init__(self, p: RadioParams, rng: np.random.Generator):
        self.p = p
        self.rng = rng
        self.busy_until = 0.0          # when the serialiser finishes the bytes already queued
        self.last_arrival = 0.0        # keeps delivery in order unless a packet is reordered
        self.queue: list[tuple[float, int, bytes]] = []   # heap of (arrival time, seq, data)
        self.seq = 0
        self.stats = {"bytes_in": 0, "bytes_out": 0, "lost": 0, "corrupted_bits": 0, "duplicated": 0,
                      "reordered": 0, "overflow": 0, "outage": 0}

    def _in_outage(self, t: float) -> bool:
        return any(s <= t < s + d for s, d in self.p.outages)

    def send(self, data: bytes, t: float) -> None:
        if not data:
            return
        p = self.p
        self.stats["bytes_in"] += len(data)
        byte_time = 10.0 / p.baud
        start = max(t, self.busy_until)
        backlog = (start - t) / byte_time
        room = int(p.buffer_bytes - backlog)
        if room < len(data):
            self.stats["overflow"] += len(data) - max(room, 0)
            data = data[:max(room, 0)]
        for k in range(0, len(data), p.packet_bytes):
            pkt = bytearray(data[k:k + p.packet_bytes])
            end = start + len(pkt) * byte_time
            start = end
            self._air(pkt, end)
        self.busy_until = max(self.busy_until, start)

    def _air(self, pkt: bytearray, t_sent: float) -> None:
        p, rng = self.p, self.rng
        if self._in_outage(t_sent):
            self.stats["outage"] += len(pkt)
            return
        if p.loss > 0:
            if p.loss_mode == "packet":
                if rng.random() < p.loss:
                    self.stats["lost"] += len(pkt)
                    return
            else:
                # a lost run starts at each byte with probability loss / burst_bytes
                keep = np.ones(len(pkt), bool)
                starts = np.flatnonzero(rng.random(len(pkt)) < p.loss / p.burst_bytes)
                for s in starts:
                    n = int(rng.geometric(1.0 / p.burst_bytes))
                    keep[s:s + n] = False
                if not keep.all():
                    self.stats["lost"] += int((~keep).sum())
                    pkt = bytearray(np.frombuffer(bytes(pkt), np.uint8)[keep].tobytes())
                    if not pkt:
                        return
        if p.bit_error_rate > 0:
            nbits = len(pkt) * 8
            flips = rng.binomial(nbits, p.bit_error_rate)
            if flips:
                for b in rng.choice(nbits, size=flips, replace=False):
                    pkt[b // 8] ^= 1 << (b % 8)
                self.stats["corrupted_bits"] += int(flips)
        arrival = t_sent + p.latency + (abs(float(rng.normal(0.0, p.jitter))) if p.jitter else 0.0)
        if p.reorder > 0 and rng.random() < p.reorder:
            arrival += p.reorder_delay
            self.stats["reordered"] += 1
        else:
            arrival = max(arrival, self.last_arrival)
            self.last_arrival = arrival
        self._push(arrival, bytes(pkt))
        if p.duplicate > 0 and rng.random() < p.duplicate:
            self.stats["duplicated"] += 1
            self._push(arrival + len(pkt) * 10.0 / p.baud, bytes(pkt))

    def _push(self, arrival: float, data: bytes) -> None:
        heapq.heappush(self.queue, (arrival, self.seq, data))
        self.seq += 1

    def deliver(self, t: float) -> bytes:
        out = []
        q = self.queue
        while q and q[0][0] <= t:
            out.append(heapq.heappop(q)[2])
        data = b"".join(out)
        self.stats["bytes_out"] += len(data)
        return data


HEARTBEAT_ID = 0


class HeartbeatDrop:
    """An uplink filter that removes the ground station's HEARTBEATs (MAVLink 1 or 2 frames of message 0)
    while `now` is inside one of `windows`, and passes every other byte: what a car sees when the ground
    station's heartbeat stalls while the rest of its traffic (poses, commands) still flows.

    Outside the windows bytes pass untouched; inside, frames are reassembled across reads (a partial
    frame waits for the rest), bytes outside any frame pass as they are."""

    def __init__(self) -> None:
        self.windows: list[tuple[float, float]] = []
        self.dropped = 0
        self._buf = b""

    def add(self, start: float, duration: float) -> None:
        self.windows.append((float(start), float(duration)))

    def active(self, t: float) -> bool:
        return any(s <= t < s + d for s, d in self.windows)

    def __call__(self, data: bytes, t: float) -> bytes:
        if not self.active(t):
            if self._buf:
                data, self._buf = self._buf + data, b""
            return data
        buf, out, i = self._buf + data, bytearray(), 0
        while i < len(buf):
            b = buf[i]
            if b not in (0xFD, 0xFE):
                out.append(b)
                i += 1
                continue
            head = 10 if b == 0xFD else 6
            if len(buf) - i < head:
                break
            n = buf[i + 1]
            size = head + n + 2 + (13 if b == 0xFD and buf[i + 2] & 0x01 else 0)
            if len(buf) - i < size:
                break
            msgid = (buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16) if b == 0xFD else buf[i + 5]
            if msgid == HEARTBEAT_ID:
                self.dropped += 1
            else:
                out += buf[i:i + size]
            i += size
        self._buf = bytes(buf[i:])
        return bytes(out)


class RadioLink:
    """A radio pair for one car: `to_car` / `to_ground` enqueue, `deliver_*` return what arrived by t."""

    def __init__(self, params: RadioParams | None = None, seed: int = 0):
        self.params = (params or RadioParams()).validate()
        ss = np.random.SeedSequence(seed)
        up, down = ss.spawn(2)
        self._up = _Direction(self.params, np.random.default_rng(up))       # ground -> car
        self._down = _Direction(self.params, np.random.default_rng(down))   # car -> ground
        self.uplink_filter: Callable[[bytes, float], bytes] | None = None    # e.g. HeartbeatDrop

    def to_car(self, data: bytes, t: float) -> None:
        if self.uplink_filter is not None:
            data = self.uplink_filter(bytes(data), t)
        self._up.send(bytes(data), t)

    def add_outage(self, start: float, duration: float) -> None:
        """Nothing gets through this one link in [start, start + duration) (both directions): one car's
        radio lost while the others keep theirs (fault injection)."""
        for d in (self._up, self._down):
            d.p = replace(d.p, outages=tuple(d.p.outages) + ((float(start), float(duration)),))

    def to_ground(self, data: bytes, t: float) -> None:
        self._down.send(bytes(data), t)

    def has_for_car(self, t: float) -> bool:
        """Whether deliver_to_car(t) would return bytes (without taking them)."""
        q = self._up.queue
        return bool(q) and q[0][0] <= t

    def deliver_to_car(self, t: float) -> bytes:
        return self._up.deliver(t)

    def deliver_to_ground(self, t: float) -> bytes:
        return self._down.deliver(t)

    @property
    def stats(self) -> dict[str, dict[str, int]]:
        return {"to_car": dict(self._up.stats), "to_ground": dict(self._down.stats)}


class PtyEndpoint:
    """The ground-station end of a radio: a pty whose slave path the ground station opens as a serial port.

    The slave side is kept open here too, so the master never sees EIO when the ground station
    closes and reopens the port. Reads and writes on the master never block.
    """

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)         # no echo, no line discipline: a byte pipe like a USB radio
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)
        self._pending = b""
        self.dropped = 0

    def read(self) -> bytes:
        """Bytes the ground station wrote since the last call (b"" when none)."""
        chunks = []
        while True:
            try:
                b = os.read(self.master, 4096)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EAGAIN):
                    break
                raise
            if not b:
                break
            chunks.append(b)
        return b"".join(chunks)

    def write(self, data: bytes) -> None:
        """Hand bytes to the ground station; what the pty cannot take now is retried on the next call."""
        data = self._pending + bytes(data)
        while data:
            try:
                n = os.write(self.master, data)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EAGAIN):
                    break
                raise
            data = data[n:]
        if len(data) > 1 << 20:          # nobody reads the port: keep the newest 1 MiB
            self.dropped += len(data) - (1 << 20)
            data = data[-(1 << 20):]
        self._pending = data

    def close(self) -> None:
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

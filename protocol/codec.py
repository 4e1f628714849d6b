"""MAVLink 2 codec for the firmware and the ground station (MicroPython-compatible).

Why a hand codec: pymavlink does not run on MicroPython. This one uses only struct, hashlib and
time, parses from a preallocated buffer (no allocation per byte) and takes its tables from
protocol/wire.py (message tables only, so a car does not hold the ids and enum constants of
protocol/messages.py in RAM), generated from the same XML as the pymavlink bindings.

API (docs/interfaces.md section 1):
    sig = Signing(key, link_id=0, accept_unsigned=False, clock_us=None)
    p = Parser(signing=None); p.feed(data); m = p.get()  # Message or None; p.stats
    k = Packer(sysid, compid, signing=None); frame = k.pack("HEARTBEAT", type=10, ...)
"""

import hashlib
import struct
import time
from array import array

try:
    from micropython import const
except ImportError:  # CPython
    def const(x):
        return x

from protocol import wire as messages

STX_V2 = const(0xFD)
STX_V1 = const(0xFE)
IFLAG_SIGNED = const(0x01)
SIGNATURE_LEN = const(13)
BUF_SIZE = const(1024)  # parser buffer; must hold at least one maximal frame (280 bytes)
MAX_FRAME = const(280)
# Signed frames older than this (in 10 us units) are rejected on a new stream: 60 s, as pymavlink.
REPLAY_WINDOW = const(6000000)
# MAVLink signing epoch 2015-01-01T00:00:00Z in Unix seconds.
MAVLINK_EPOCH_UNIX = const(1420070400)

_STATS = ("frames_ok", "bad_crc", "bad_signature", "replay", "unsigned_rejected",
          "dropped_bytes", "unknown_msgid", "mavlink1", "bad_length")


def _make_table():
    # array('H'): 512 bytes in one block, where a tuple of 256 ints takes 2 kB on a 64-bit port
    t = array("H", bytes(512))
    for i in range(256):
        c = i
        for _ in range(8):
            if c & 1:
                c = (c >> 1) ^ 0x8408
            else:
                c >>= 1
        t[i] = c
    return t


_CRC_TABLE = _make_table()
_ZEROS = bytes(256)

try:
    _Struct = struct.Struct
except AttributeError:  # MicroPython
    _Struct = None
_unpack_from = struct.unpack_from


def crc_x25(data, crc=0xFFFF):
    """MAVLink's X.25 (CRC-16/MCRF4XX) over data, continuing from crc."""
    t = _CRC_TABLE
    for b in data:
        crc = (crc >> 8) ^ t[(crc ^ b) & 0xFF]
    return crc


def _frame_crc_bytes(buf, start, end, extra):
    """CRC of buf[start:end] then the CRC_EXTRA byte, one byte per step (small memory)."""
    t = _CRC_TABLE
    crc = 0xFFFF
    for b in memoryview(buf)[start:end]:
        crc = (crc >> 8) ^ t[(crc ^ b) & 0xFF]
    return (crc >> 8) ^ t[(crc ^ extra) & 0xFF]


try:
    from binascii import crc_hqx as _crc_hqx  # CPython; MicroPython's binascii lacks it
except ImportError:
    _crc_hqx = None

if _crc_hqx is not None:
    # MCRF4XX is the bit-reflected form of the CRC-CCITT that binascii.crc_hqx computes in C:
    # crc(data) = reverse16(crc_hqx(reverse8 of each byte, 0xFFFF)). Same result, ~5x faster.
    _REV = bytes(int("{:08b}".format(i)[::-1], 2) for i in range(256))
    _REV1 = tuple(bytes((_REV[i],)) for i in range(256))

    def _frame_crc(buf, start, end, extra):
        """CRC of buf[start:end] then the CRC_EXTRA byte."""
        c = _crc_hqx(_REV1[extra], _crc_hqx(buf[start:end].translate(_REV), 0xFFFF))
        r = _REV
        return (r[c & 0xFF] << 8) | r[c >> 8]
else:
    _frame_crc = _frame_crc_bytes


def _unpacker(fmt):
    if _Struct is not None:
        return _Struct(fmt).unpack_from
    unpack_from = struct.unpack_from

    def unpack(buf, off):
        return unpack_from(fmt, buf, off)
    return unpack


def _packer(fmt):
    if _Struct is not None:
        return _Struct(fmt).pack_into
    pack_into = struct.pack_into

    def pack(buf, off, *values):
        return pack_into(fmt, buf, off, *values)
    return pack


_TABLES = {}


def _table(msgid):
    """Per-message decode/encode table, built once: (name, crc_extra, wire_len, unpack, pack,
    names, layout) with layout None when every field is a scalar number."""
    t = _TABLES.get(msgid)
    if t is not None:
        return t
    info = messages.MESSAGES.get(msgid)
    if info is None:
        return None
    name, crc_extra, wire_len, fmt, names, alens = info
    chars = []
    i = 1
    for _ in names:  # one format token per field: optional count + code
        j = i
        while fmt[j] in "0123456789":
            j += 1
        chars.append(fmt[j] == "s")
        i = j + 1
    layout = None
    if any(alens):
        layout = []
        idx = 0
        for k in range(len(names)):
            n = alens[k]
            if chars[k]:
                layout.append((names[k], idx, -n))  # char[n]: one bytes value
                idx += 1
            elif n:
                layout.append((names[k], idx, n))
                idx += n
            else:
                layout.append((names[k], idx, 0))
                idx += 1
        layout = tuple(layout)
    if _Struct is None:   # MicroPython: the format itself, no two closures per message in RAM
        t = (name, crc_extra, wire_len, fmt, fmt, names, layout)
    else:
        t = (name, crc_extra, wire_len, _unpacker(fmt), _packer(fmt), names, layout)
    _TABLES[msgid] = t
    return t


class Message:
    """One decoded frame. fields: dict name -> value (char[N] -> bytes without trailing NULs,
    other arrays -> tuples). signed is True only when a signature was verified; link_id is the
    signature's link id (None for unsigned frames)."""

    __slots__ = ("msgid", "name", "sysid", "compid", "seq", "fields", "signed", "link_id")

    def __init__(self, msgid, name, sysid, compid, seq, fields, signed, link_id):
        self.msgid = msgid
        self.name = name
        self.sysid = sysid
        self.compid = compid
        self.seq = seq
        self.fields = fields
        self.signed = signed
        self.link_id = link_id

    def __repr__(self):
        return "Message(%s sys=%d comp=%d seq=%d %r%s)" % (
            self.name, self.sysid, self.compid, self.seq, self.fields, " signed" if self.signed else "")


def _default_clock_us():
    """Microseconds since the MAVLink epoch from the system clock (Unix or MicroPython 2000 epoch)."""
    try:
        now_us = time.time_ns() // 1000
    except AttributeError:
        now_us = int(time.time() * 1000000)
    try:
        epoch_year = time.gmtime(0)[0]
    except (AttributeError, OSError):
        epoch_year = 1970
    if epoch_year == 2000:  # MicroPython boards count from 2000-01-01
        now_us += 946684800 * 1000000
    return now_us - MAVLINK_EPOCH_UNIX * 1000000


class Signing:
    """MAVLink 2 signing state shared by a link's Parser and Packer.

    key: 32-byte secret. link_id: put in outgoing signatures. accept_unsigned: bool, or a callable
    msgid -> bool (e.g. to allow unsigned RADIO_STATUS). clock_us: callable returning microseconds
    since 2015-01-01; the signing timestamp (10 us units) never goes backwards and follows the
    newest timestamp seen, so a board without a real-time clock still signs acceptably.
    timestamp: last used/seen timestamp (persist it across reboots to keep replay protection).
    """

    def __init__(self, key, link_id=0, accept_unsigned=False, clock_us=None):
        key = bytes(key)
        if len(key) != 32:
            raise ValueError("signing key must be 32 bytes, got %d" % len(key))
        if not 0 <= link_id <= 255:
            raise ValueError("link_id must be 0..255, got %r" % (link_id,))
        self.key = key
        self.link_id = link_id
        self.accept_unsigned = accept_unsigned
        self.clock_us = clock_us if clock_us is not None else _default_clock_us
        self.timestamp = 0
        self._streams = {}

    def _now(self):
        now = self.clock_us() // 10
        if now > self.timestamp:
            return now
        return self.timestamp

    def allows_unsigned(self, msgid):
        a = self.accept_unsigned
        if callable(a):
            return bool(a(msgid))
        return bool(a)

    def next_timestamp(self):
        """Timestamp for an outgoing frame: the clock, but always above every timestamp used or seen."""
        now = self.clock_us() // 10
        if now <= self.timestamp:
            now = self.timestamp + 1
        self.timestamp = now
        return now

    def digest(self, buf, start, end):
        """First 6 bytes of SHA-256(key + buf[start:end])."""
        h = hashlib.sha256(self.key)
        h.update(memoryview(buf)[start:end])
        return h.digest()[:6]

    def verify(self, buf, start, sig_off, sysid, compid):
        """0 if the signature block at sig_off is valid and fresh, 1 bad signature, 2 replay."""
        if self.digest(buf, start, sig_off + 7) != bytes(memoryview(buf)[sig_off + 7:sig_off + 13]):
            return 1
        lo, hi = struct.unpack_from("<IH", buf, sig_off + 1)
        ts = lo | (hi << 32)
        key = (buf[sig_off] << 16) | (sysid << 8) | compid
        last = self._streams.get(key)
        if last is None:
            if ts + REPLAY_WINDOW < self._now():
                return 2
        elif ts <= last:
            return 2
        self._streams[key] = ts
        if ts > self.timestamp:
            self.timestamp = ts
        return 0


class Parser:
    """Streaming MAVLink 2 (and 1) parser: feed() any chunks, get() decoded Messages.

    Garbage is skipped byte by byte until a frame with a valid length and CRC; frames with unknown
    message ids are skipped whole (when followed by a start byte or the end of the data). With
    signing set, unsigned frames are dropped unless accept_unsigned allows them, and frames with
    bad or replayed signatures are dropped; with signing None signatures are not checked.
    """

    def __init__(self, signing=None):
        self.signing = signing
        self._buf = bytearray(BUF_SIZE)
        self._mv = memoryview(self._buf)
        self._pay = bytearray(256)
        self._pmv = memoryview(self._pay)
        self._zmv = memoryview(_ZEROS)
        self._s = 0
        self._e = 0
        self._out = []
        self._oi = 0
        self._c = [0] * len(_STATS)  # counters in _STATS order

    @property
    def stats(self):
        c = self._c
        return dict((_STATS[i], c[i]) for i in range(len(_STATS)))

    def feed(self, data):
        """Append received bytes (bytes, bytearray or memoryview of any length) and parse them."""
        n = len(data)
        if n == 0:
            return
        dmv = memoryview(data)
        off = 0
        mv = self._mv
        while off < n:
            s = self._s
            e = self._e
            if s == e:
                s = e = 0
            elif e == BUF_SIZE or (s > BUF_SIZE - MAX_FRAME and e - s < s):
                self._buf[0:e - s] = self._buf[s:e]
                e -= s
                s = 0
            k = BUF_SIZE - e
            if k > n - off:
                k = n - off
            mv[e:e + k] = dmv[off:off + k]
            self._s = s
            self._e = e + k
            off += k
            self._parse()

    def get(self):
        """The next decoded Message, or None when none is ready."""
        out = self._out
        i = self._oi
        if i >= len(out):
            return None
        m = out[i]
        i += 1
        if i >= len(out):
            out.clear()
            i = 0
        else:
            out[i - 1] = None
        self._oi = i
        return m

    def pending(self):
        """Number of decoded messages waiting for get()."""
        return len(self._out) - self._oi

    def _parse(self):
        """Decode the whole frames in buf[_s:_e] into _out; a partial frame waits for more bytes.

        Why these helpers: the walk stays small-int arithmetic (no allocation on MicroPython);
        resync, admission (signing) and field decoding allocate nothing but the message itself."""
        buf = self._buf
        c = self._c
        sig = self.signing
        out = self._out
        table = _table
        frame_crc = _frame_crc
        s = self._s
        e = self._e
        while s < e:
            avail = e - s
            stx = buf[s]
            if stx != STX_V2 and stx != STX_V1:
                s = self._resync(s, e)
                continue
            v2 = stx == STX_V2
            hlen = 10 if v2 else 6  # header after STX: len, [incompat, compat,] seq, sys, comp, msgid (3 or 1 bytes)
            if avail < hlen + 2:
                break
            plen = buf[s + 1]
            iflags = buf[s + 2] if v2 else 0
            if iflags & 0xFE:  # incompatibility flag we do not understand
                c[5] += 1
                s += 1
                continue
            flen = plen + hlen + 2 + (SIGNATURE_LEN if iflags else 0)
            if avail < flen:
                break
            h = s + 4 if v2 else s + 2
            seq, sysid, compid = buf[h], buf[h + 1], buf[h + 2]  # a 3-tuple assignment allocates no tuple
            msgid = (buf[h + 3] | (buf[h + 4] << 8) | (buf[h + 5] << 16)) if v2 else buf[h + 3]
            t = table(msgid)
            if t is None:
                # Whole unknown frame if it ends where the data ends or another frame starts;
                # otherwise the start byte was probably noise.
                if avail == flen or buf[s + flen] == STX_V2 or buf[s + flen] == STX_V1:
                    c[6] += 1
                    s += flen
                else:
                    c[5] += 1
                    s += 1
                continue
            p = s + hlen + plen
            if frame_crc(buf, s + 1, p, t[1]) != (buf[p] | (buf[p + 1] << 8)):
                c[1] += 1
                c[5] += 1
                s += 1
                continue
            if plen > t[2]:
                c[8] += 1
                s += flen
                continue
            admit = self._admit(iflags, s, p, sysid, compid, msgid) if iflags or sig is not None else _UNSIGNED
            if admit >= 0:  # a counter index: dropped (bad signature, replay, unsigned)
                c[admit] += 1
                s += flen
                continue
            fields = _fields(t, self._values(t, s + hlen, plen))
            out.append(Message(msgid, t[0], sysid, compid, seq, fields, admit == _SIGNED,
                               buf[p + 2] if iflags else None))
            c[0] += 1
            if hlen == 6:
                c[7] += 1
            s += flen
        self._s = s
        self._e = e

    def _resync(self, s, e):
        """Index of the next start byte at or after s (e if none); the skipped bytes count as garbage."""
        buf = self._buf
        i2 = buf.find(b"\xfd", s, e)
        i1 = buf.find(b"\xfe", s, e)
        if i2 < 0 or (0 <= i1 < i2):
            i2 = i1
        if i2 < 0:
            i2 = e
        self._c[5] += i2 - s
        return i2

    def _admit(self, iflags, s, p, sysid, compid, msgid):
        """_UNSIGNED or _SIGNED to accept the frame, else the index of the counter its drop adds to."""
        sig = self.signing
        if iflags:
            if sig is None:
                return _UNSIGNED      # signatures are not checked without signing
            v = sig.verify(self._buf, s, p + 2, sysid, compid)
            if v:
                return 2 if v == 1 else 3
            return _SIGNED
        if sig is not None and not sig.allows_unsigned(msgid):
            return 4
        return _UNSIGNED

    def _values(self, t, start, plen):
        """The unpacked payload at buf[start:start + plen], zero-extended to the wire length (MAVLink 2 truncation)."""
        wl = t[2]
        if plen < wl:
            pm = self._pmv
            pm[0:plen] = self._mv[start:start + plen]
            pm[plen:wl] = self._zmv[0:wl - plen]
            return _unpack_from(t[3], self._pay, 0) if _Struct is None else t[3](self._pay, 0)
        return _unpack_from(t[3], self._buf, start) if _Struct is None else t[3](self._buf, start)


_UNSIGNED = -1
_SIGNED = -2


def _fields(t, vals):
    """Field name -> value for one message: scalars, arrays as tuples, char arrays without trailing NULs."""
    layout = t[6]
    if layout is None:
        names = t[5]
        if _Struct is not None:  # CPython: fastest
            return dict(zip(names, vals))  # noqa: B905 (MicroPython zip has no strict=)
        fields = {}  # MicroPython: dict(zip()) allocates ~4x more than this loop
        for i in range(len(names)):
            fields[names[i]] = vals[i]
        return fields
    fields = {}
    for name, idx, n in layout:
        if n == 0:
            fields[name] = vals[idx]
        elif n < 0:
            v = vals[idx]
            j = len(v)
            while j and v[j - 1] == 0:
                j -= 1
            fields[name] = v[:j]
        else:
            fields[name] = tuple(vals[idx:idx + n])
    return fields


_ENC = {}
try:
    _KEYVIEWS = {}.keys() <= frozenset()  # CPython: fast subset test on dict keys
except TypeError:
    _KEYVIEWS = False
_pack_header = _packer("<BBBBBBBHB")


def _encoder(name):
    msgid = None
    for mid in messages.MESSAGES:   # once per message name (then cached): no name -> id dict in RAM
        if messages.MESSAGES[mid][0] == name:
            msgid = mid
            break
    if msgid is None:
        raise ValueError("unknown message %r (not in protocol/wire.py); known: %s" % (
            name, ", ".join(sorted(m[0] for m in messages.MESSAGES.values()))))
    t = _table(msgid)
    # the field-name check: a frozenset on CPython (fast subset test), the names tuple on the car
    # (no set per message in RAM; at most ~16 names, all interned, so `in` is a pointer scan)
    e = (msgid, t, frozenset(t[5]) if _KEYVIEWS else t[5])
    _ENC[name] = e
    return e


class Packer:
    """Builds MAVLink 2 frames from a sysid/compid, with zero-truncated payloads and, when signing
    is set, a signature. seq counts up per frame."""

    def __init__(self, sysid, compid, signing=None):
        if not (0 <= sysid <= 255 and 0 <= compid <= 255):
            raise ValueError("sysid and compid must be 0..255, got %r, %r" % (sysid, compid))
        self.sysid = sysid
        self.compid = compid
        self.signing = signing
        self.seq = 0
        self._buf = bytearray(MAX_FRAME)
        self._mv = memoryview(self._buf)

    def pack(self, name, **fields):
        """A full frame (bytes) for message `name`; missing fields are 0, char fields take str or
        bytes (truncated to their size), array fields take sequences (zero-padded)."""
        return bytes(self.pack_view(name, **fields))

    def pack_view(self, name, **fields):
        """As pack(), but a memoryview of the packer's own buffer, valid until the next pack: the
        car writes it straight to its UART instead of allocating a bytes object per frame."""
        e = _ENC.get(name)
        if e is None:
            e = _encoder(name)
        msgid, t, nameset = e
        names = t[5]
        layout = t[6]
        if _KEYVIEWS:
            ok = fields.keys() <= nameset
        else:
            ok = True
            for k in fields:
                if k not in nameset:
                    ok = False
        if not ok:
            bad = [k for k in fields if k not in nameset]
            raise ValueError("%s has no field %r; fields: %s" % (name, bad[0], ", ".join(names)))
        if msgid == 0 and "mavlink_version" not in fields:
            fields["mavlink_version"] = messages.MAVLINK_VERSION
        if layout is None:
            get = fields.get
            vals = [get(k, 0) for k in names]
        else:
            vals = []
            for fname, _idx, n in layout:
                v = fields.get(fname, 0)
                if n == 0:
                    vals.append(v)
                elif n < 0:
                    if isinstance(v, int):
                        v = b""
                    elif isinstance(v, str):
                        v = v.encode()
                    vals.append(bytes(v[:-n]))
                else:
                    if isinstance(v, int):
                        v = ()
                    if len(v) > n:
                        raise ValueError("%s.%s takes at most %d values, got %d" % (name, fname, n, len(v)))
                    vals.extend(v)
                    for _ in range(n - len(v)):
                        vals.append(0)
        buf = self._buf
        wl = t[2]
        try:
            if _Struct is None:
                struct.pack_into(t[4], buf, 10, *vals)
            else:
                t[4](buf, 10, *vals)
        except Exception as exc:  # struct.error (CPython) / ValueError, OverflowError (MicroPython)
            raise ValueError("cannot pack %s: %s" % (name, exc)) from None
        plen = wl
        while plen > 1 and buf[9 + plen] == 0:
            plen -= 1
        sig = self.signing
        _pack_header(buf, 0, STX_V2, plen, 0 if sig is None else IFLAG_SIGNED, 0, self.seq, self.sysid,
                     self.compid, msgid & 0xFFFF, msgid >> 16)
        self.seq = (self.seq + 1) & 0xFF
        mv = self._mv
        p = 10 + plen
        crc = _frame_crc(buf, 1, p, t[1])
        buf[p] = crc & 0xFF
        buf[p + 1] = crc >> 8
        flen = p + 2
        if sig is not None:
            ts = sig.next_timestamp()
            buf[flen] = sig.link_id
            struct.pack_into("<IH", buf, flen + 1, ts & 0xFFFFFFFF, ts >> 32)
            buf[flen + 7:flen + 13] = sig.digest(buf, 0, flen + 7)
            flen += SIGNATURE_LEN
        return mv[0:flen]

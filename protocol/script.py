"""Motion scripts as MAVLink mission items (docs/interfaces.md section 3), MicroPython-compatible.

Why: a primitive planned on the ground station travels to the car as a standard MISSION upload of
MISSION_ITEM_INT items with custom commands, so stock MAVLink tooling can carry it. Item 0 is a
TAILBOT_SEG_HEADER, items 1..n are segments. Values are stored as they survive the wire (float32
params, x/y on the 1e-4 m grid), so from_mission_items(to_mission_items(s)) == s exactly.
"""

import math
import struct

try:
    from micropython import const
except ImportError:  # CPython
    def const(x):
        return x

# TAILBOT_SEG_* (protocol/tailbot.xml) as const(): the car does not load protocol/messages.py.
# tests/firmware/test_fw_budget.py checks them against messages.py.
HEADER = const(31020)
LINE = const(31000)
ARC = const(31001)
STRIKE = const(31002)
WIND = const(31003)
UNWIND = const(31004)
DOCK = const(31005)
SPLIT = const(31006)
PAIR = const(31007)
HOLD = const(31008)
HOOK = const(31009)
_MAV_FRAME_LOCAL_NED = const(1)
_MAV_MISSION_TYPE_MISSION = const(0)

KINDS = {
    LINE: "LINE", ARC: "ARC", STRIKE: "STRIKE", WIND: "WIND", UNWIND: "UNWIND", DOCK: "DOCK",
    SPLIT: "SPLIT", PAIR: "PAIR", HOLD: "HOLD", HOOK: "HOOK",
}
END_NAMES = ("DISTANCE", "OBJECT_STOPPED", "DOCKED", "UNDOCKED", "HOOKED", "UNHOOKED", "TIME")

MAX_SPEED = 5.0         # m/s, either direction
MAX_TIMEOUT = 3600.0    # s
MAX_COORD = 1000.0      # m, |x| and |y| (int32 at 1e-4 m holds +-214 km)
MAX_SWEEP = 8 * 3.141592653589793  # rad
MAX_TURNS = 20.0
MAX_SEGMENTS = 255      # TAILBOT_SCRIPT_STATUS.segment is a uint8
MAX_SCRIPT_ID = 16777215  # script ids travel in a float32 param: exact up to 2**24 - 1
XY_SCALE = 10000        # MISSION_ITEM_INT x, y = metres * 1e4


def _f32(v):
    return struct.unpack("<f", struct.pack("<f", v))[0]


def _num(v, what):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError("%s must be a number, got %r" % (what, v))
    if v - v != 0:  # NaN or infinity
        raise ValueError("%s must be finite, got %r" % (what, v))
    return float(v)


def _int(v, lo, hi, what):
    x = _num(v, what)
    if x != int(x) or not lo <= x <= hi:
        raise ValueError("%s must be an integer in %d..%d, got %r" % (what, lo, hi, v))
    return int(x)


def _range(x, lo, hi, what):
    if not lo <= x <= hi:
        raise ValueError("%s must be in %g..%g, got %r" % (what, lo, hi, x))
    return x


def kind_of(kind):
    """Segment command id from an id (31000..) or a name ("LINE", "TAILBOT_SEG_LINE")."""
    if isinstance(kind, str):
        name = kind.upper()
        if name.startswith("TAILBOT_SEG_"):
            name = name[12:]
        for k, n in KINDS.items():
            if n == name:
                return k
        raise ValueError("unknown segment kind %r; use one of %s" % (kind, ", ".join(KINDS.values())))
    if kind not in KINDS:
        raise ValueError("unknown segment command %r; use one of %s" % (kind, ", ".join(KINDS.values())))
    return kind


class Segment:
    """One closed-loop behaviour: kind (TAILBOT_SEG_* id or name), speed m/s (< 0 reverse; HOOK:
    1 arm / 0 disarm), end condition (TAILBOT_END_*), timeout s, arg (param4), x, y (m), z."""

    def __init__(self, kind, speed=0.0, end=0, timeout=10.0, arg=0.0, x=0.0, y=0.0, z=0.0):
        kind = kind_of(kind)
        name = KINDS[kind]
        speed = _f32(_range(_num(speed, name + " speed"), -MAX_SPEED, MAX_SPEED, name + " speed"))
        end = _int(end, 0, len(END_NAMES) - 1, name + " end condition")
        timeout = _f32(_num(timeout, name + " timeout"))
        if not 0.0 < timeout <= MAX_TIMEOUT:
            raise ValueError("%s timeout must be in (0, %g] s, got %r" % (name, MAX_TIMEOUT, timeout))
        arg = _f32(_num(arg, name + " arg"))
        x = _range(_num(x, name + " x"), -MAX_COORD, MAX_COORD, name + " x")
        y = _range(_num(y, name + " y"), -MAX_COORD, MAX_COORD, name + " y")
        x = int(round(x * XY_SCALE)) / XY_SCALE
        y = int(round(y * XY_SCALE)) / XY_SCALE
        z = _f32(_num(z, name + " z"))
        if kind == HOLD and speed != 0.0:
            raise ValueError("HOLD speed must be 0, got %r" % speed)
        if kind == HOOK and speed not in (0.0, 1.0):
            raise ValueError("HOOK param1 must be 1 (arm) or 0 (disarm), got %r" % speed)
        if kind in (ARC, STRIKE):
            _range(arg, -MAX_SWEEP, MAX_SWEEP, name + " sweep")
            if arg == 0.0 and end == 0:
                raise ValueError("%s sweep must be non-zero when the end condition is DISTANCE" % name)
        if kind in (WIND, UNWIND):
            _range(arg, -MAX_TURNS, MAX_TURNS, name + " turns")
            if not z > 0.0:
                raise ValueError("%s radius (z) must be > 0, got %r" % (name, z))
        if kind in (DOCK, SPLIT) and arg not in (0.0, 1.0):
            raise ValueError("%s role (arg) must be 0 or 1, got %r" % (name, arg))
        if kind == DOCK:
            _int(z, 1, 255, "DOCK partner sysid (z)")
        if kind == SPLIT and z < 0.0:
            raise ValueError("SPLIT distance (z) must be >= 0, got %r" % z)
        if kind == PAIR:
            _int(arg, 1, 255, "PAIR leader sysid (arg)")
        if kind == LINE and end == 1 and arg < 0.0:
            raise ValueError("LINE minimum distance (arg) for OBJECT_STOPPED must be >= 0, got %r" % arg)
        if kind in (LINE, ARC, WIND, UNWIND, PAIR) and end == 0 and speed == 0.0:
            raise ValueError("%s with end condition DISTANCE needs a non-zero speed" % name)
        self.kind = kind
        self.speed = speed
        self.end = end
        self.timeout = timeout
        self.arg = arg
        self.x = x
        self.y = y
        self.z = z

    def _key(self):
        return (self.kind, self.speed, self.end, self.timeout, self.arg, self.x, self.y, self.z)

    def __eq__(self, other):
        return isinstance(other, Segment) and self._key() == other._key()

    def __ne__(self, other):
        return not self.__eq__(other)

    def __repr__(self):
        return "Segment(%s, speed=%r, end=%s, timeout=%r, arg=%r, x=%r, y=%r, z=%r)" % (
            KINDS[self.kind], self.speed, END_NAMES[self.end], self.timeout, self.arg, self.x, self.y, self.z)


_PACK = "<iiiiffff"     # kind, end, x and y on the 1e-4 m grid, speed, timeout, arg, z (float32: exact)
_PACK_LEN = 32


class Packed:
    """Segments stored 32 bytes each in one buffer allocated up front, not as objects: how the car
    keeps an upload (a Segment object is ~360 B on the 64-bit unix port, its floats boxed; 64 of them
    do not fit the 128k board heap). Indexing rebuilds the Segment, equal to the one appended."""

    def __init__(self, n):
        self.buf = bytearray(_PACK_LEN * n)
        self.n = 0

    def append(self, s):
        struct.pack_into(_PACK, self.buf, _PACK_LEN * self.n, s.kind, s.end, int(round(s.x * XY_SCALE)),
                         int(round(s.y * XY_SCALE)), s.speed, s.timeout, s.arg, s.z)
        self.n += 1

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        if i < 0:
            i += self.n
        if not 0 <= i < self.n:
            raise IndexError("segment index out of range")
        k, e, x, y, v, t, a, z = struct.unpack_from(_PACK, self.buf, _PACK_LEN * i)
        return Segment(k, v, e, t, a, x / XY_SCALE, y / XY_SCALE, z)

    def __iter__(self):
        for i in range(self.n):
            yield self[i]


class Script:
    """A motion script: id (0..2**24-1, unique per run), segments, target object tag id (-1 none),
    role (TAILBOT_ROLE_*: 0 solo, 1 anchor, 2 follower, 3 leader)."""

    def __init__(self, script_id, segments, target=-1, role=0):
        self.script_id = _int(script_id, 0, MAX_SCRIPT_ID, "script id")
        if not isinstance(segments, Packed):   # Packed holds only validated Segments
            segments = tuple(segments)
            for i, seg in enumerate(segments):
                if not isinstance(seg, Segment):
                    raise ValueError("segment %d is %r, not a Segment" % (i + 1, seg))
        if not 1 <= len(segments) <= MAX_SEGMENTS:
            raise ValueError("a script needs 1..%d segments, got %d" % (MAX_SEGMENTS, len(segments)))
        self.segments = segments
        self.target = _int(target, -1, MAX_SCRIPT_ID, "target tag id")
        self.role = _int(role, 0, 3, "role")

    def __eq__(self, other):
        return (isinstance(other, Script) and self.script_id == other.script_id and self.target == other.target
                and self.role == other.role and tuple(self.segments) == tuple(other.segments))

    def __ne__(self, other):
        return not self.__eq__(other)

    def __repr__(self):
        return "Script(%d, %r, target=%d, role=%d)" % (self.script_id, list(self.segments), self.target, self.role)


def _item(seq, command, p1, p2, p3, p4, x, y, z, target_system, target_component):
    return {
        "target_system": target_system, "target_component": target_component, "seq": seq,
        "frame": _MAV_FRAME_LOCAL_NED, "command": command, "current": 0, "autocontinue": 1,
        "param1": p1, "param2": p2, "param3": p3, "param4": p4, "x": x, "y": y, "z": z,
        "mission_type": _MAV_MISSION_TYPE_MISSION,
    }


def to_mission_items(script, target_system=0, target_component=0):
    """MISSION_ITEM_INT field dicts (seq 0 header, then one per segment) for the MISSION upload."""
    if not isinstance(script, Script):
        raise ValueError("expected a Script, got %r" % (script,))
    return [mission_item(script, i, target_system, target_component) for i in range(len(script.segments) + 1)]


def mission_item(script, seq, target_system=0, target_component=0):
    """The MISSION_ITEM_INT field dict of item seq (0 = header): what a car sends back on a mission
    download without keeping the uploaded items (the values survive the wire exactly)."""
    if seq == 0:
        return _item(0, HEADER, float(script.script_id), float(len(script.segments)), float(script.target),
                     float(script.role), 0, 0, 0.0, target_system, target_component)
    s = script.segments[seq - 1]
    return _item(seq, s.kind, s.speed, float(s.end), s.timeout, s.arg, int(round(s.x * XY_SCALE)),
                 int(round(s.y * XY_SCALE)), s.z, target_system, target_component)


def _check_item(it):
    if it.get("frame", _MAV_FRAME_LOCAL_NED) != _MAV_FRAME_LOCAL_NED:
        raise ValueError("item %d: frame %r, expected MAV_FRAME_LOCAL_NED (%d, the arena frame)" % (
            it["seq"], it["frame"], _MAV_FRAME_LOCAL_NED))
    if it.get("mission_type", 0) != _MAV_MISSION_TYPE_MISSION:
        raise ValueError("item %d: mission_type %r, expected MAV_MISSION_TYPE_MISSION" % (
            it["seq"], it["mission_type"]))


def header_of(item):
    """(script id, segment count, target, role) from the header item (seq 0), validated; the car
    checks items one at a time as they arrive instead of keeping them all."""
    _check_item(item)
    if item.get("command") != HEADER:
        raise ValueError("item 0 must be TAILBOT_SEG_HEADER (%d), got command %r" % (HEADER, item.get("command")))
    n = _int(item.get("param2", 0), 0, MAX_SEGMENTS, "header segment count")
    sid = _int(item.get("param1", 0.0), 0, MAX_SCRIPT_ID, "script id")
    target = _int(item.get("param3", -1.0), -1, MAX_SCRIPT_ID, "target tag id")
    role = _int(item.get("param4", 0.0), 0, 3, "role")
    return sid, n, target, role


def segment_of(item):
    """The Segment of a segment item (seq >= 1), validated (ValueError names the item)."""
    _check_item(item)
    try:
        return Segment(item.get("command"), item.get("param1", 0.0), item.get("param2", 0.0),
                       item.get("param3", 0.0), item.get("param4", 0.0),
                       _num(item.get("x", 0), "x") / XY_SCALE, _num(item.get("y", 0), "y") / XY_SCALE,
                       item.get("z", 0.0))
    except ValueError as exc:
        raise ValueError("item %d: %s" % (item.get("seq", -1), exc)) from None


def from_mission_items(items):
    """Script from received MISSION_ITEM_INT field dicts (any order; seq must be 0..n)."""
    items = list(items)
    if not items:
        raise ValueError("empty mission: a script needs a header item and at least one segment")
    byseq = {}
    for it in items:
        try:
            seq = it["seq"]
        except (KeyError, TypeError):
            raise ValueError("mission item %r has no seq" % (it,)) from None
        if seq in byseq:
            raise ValueError("duplicate mission item seq %r" % (seq,))
        byseq[seq] = it
    for i in range(len(items)):
        if i not in byseq:
            raise ValueError("mission item seq %d missing (items must be numbered 0..%d)" % (i, len(items) - 1))
    for it in items:
        _check_item(it)
    h = byseq[0]
    if h.get("command") != HEADER:
        raise ValueError("item 0 must be TAILBOT_SEG_HEADER (%d), got command %r" % (HEADER, h.get("command")))
    n = _int(h.get("param2", 0), 0, MAX_SEGMENTS, "header segment count")
    if n != len(items) - 1:
        raise ValueError("header says %d segments but %d items follow" % (n, len(items) - 1))
    segs = [segment_of(byseq[i]) for i in range(1, len(items))]
    return Script(h.get("param1", 0.0), segs, target=h.get("param3", -1.0), role=h.get("param4", 0.0))


# ---- how the car reads a segment's geometry: the part of the motion model (protocol/motion.py) the
# car's executor runs. Here, not in a module of its own, because the car loads this module at boot
# for uploads anyway, and every module costs its own heap (session 7: one more made docking uploads fail).

def turn(kind, arg, z, x, y, cx, cy):
    """(sweep rad, radius, direction +1/-1) of a turning segment started at (x, y): ARC sweeps `arg` on
    its start distance from the centre (cx, cy); WIND/UNWIND `arg` turns on radius z (the start
    distance when z <= 0); STRIKE `arg` on radius z (0: the lock circle)."""
    sweep = arg
    r = z
    if kind == WIND or kind == UNWIND:
        sweep = 6.283185307179586 * arg
    if (kind == ARC or r <= 0.0) and kind != STRIKE:
        r = math.sqrt((x - cx) * (x - cx) + (y - cy) * (y - cy))
    return sweep, r, (-1.0 if sweep < 0 else 1.0)


def split_target(x, y, h, speed, arg, z):
    """End point of a SPLIT started at (x, y, h): z along (speed >= 0) or against the heading for
    role 1 (arg 1), where it is for role 0."""
    d = z if int(arg) != 0 else 0.0
    s = -1.0 if speed < 0 else 1.0
    return x + s * d * math.cos(h), y + s * d * math.sin(h)

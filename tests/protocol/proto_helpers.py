"""Shared helpers for the protocol tests: field layouts, hypothesis strategies, pymavlink glue and
the MicroPython driver client."""

from __future__ import annotations

import json
import random
import re
import struct
import subprocess
from pathlib import Path
from typing import Any

from hypothesis import strategies as st

from protocol import messages

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
INT_RANGES = {
    "B": (0, 255), "b": (-128, 127), "H": (0, 65535), "h": (-32768, 32767), "I": (0, 2**32 - 1),
    "i": (-(2**31), 2**31 - 1), "Q": (0, 2**64 - 1), "q": (-(2**63), 2**63 - 1),
}
TEXT = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126))


def layout(msgid: int) -> list[tuple[str, str, int]]:
    """(field name, struct code, array length or 0) in wire order."""
    _name, _crc, _wl, fmt, names, alens = messages.MESSAGES[msgid]
    codes = re.findall(r"\d*([A-Za-z])", fmt[1:])
    assert len(codes) == len(names), fmt
    return [(n, c, a) for n, c, a in zip(names, codes, alens, strict=True)]


def random_fields(rng: random.Random, msgid: int) -> dict:
    out = {}
    for name, code, n in layout(msgid):
        def one(code=code):
            if rng.random() < 0.3:
                return 0
            if code in INT_RANGES:
                lo, hi = INT_RANGES[code]
                return rng.randint(lo, hi)
            while True:
                v = struct.unpack("<f", struct.pack("<I", rng.getrandbits(32)))[0]
                if v == v:
                    return v
        if code == "s":
            out[name] = bytes(rng.randrange(32, 127) for _ in range(rng.randrange(n + 1)))
        elif n:
            out[name] = tuple(one() for _ in range(n))
        else:
            out[name] = one()
    if msgid == 0:
        out["mavlink_version"] = 3
    return out


def scalar(code: str) -> st.SearchStrategy:
    if code in INT_RANGES:
        lo, hi = INT_RANGES[code]
        return st.integers(lo, hi)
    if code == "f":
        return st.floats(width=32, allow_nan=False)
    return st.floats(allow_nan=False)


def fields_strategy(msgid: int) -> st.SearchStrategy:
    """Random field values for a message; zeros are favoured so payload truncation is exercised."""
    parts = {}
    for name, code, n in layout(msgid):
        if code == "s":
            parts[name] = TEXT.filter(lambda s, n=n: len(s) <= n).map(str.encode)
        else:
            one = st.one_of(st.just(0), scalar(code))
            parts[name] = st.lists(one, min_size=n, max_size=n).map(tuple) if n else one
    return st.fixed_dictionaries(parts)


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def expected(msgid: int, fields: dict) -> dict:
    """What a decoder must return for `fields` (float32 rounding, NULs stripped)."""
    out = {}
    for name, code, n in layout(msgid):
        v = fields.get(name, b"" if code == "s" else ((0,) * n if n else 0))
        if code == "f":
            v = tuple(f32(x) for x in v) if n else f32(v)
        elif code == "s":
            v = bytes(v).rstrip(b"\0")
        elif n:
            v = tuple(v)
        out[name] = v
    return out


def pm_message(mod, msgid: int, fields: dict):
    cls = mod.mavlink_map[msgid]
    args = {}
    for name, code, n in layout(msgid):
        if code == "s":
            args[name] = fields.get(name, b"")
        elif n:
            args[name] = list(fields.get(name, (0,) * n))
        else:
            args[name] = fields.get(name, 0)
    return cls(**args)


def pm_fields(m, msgid: int) -> dict:
    out = {}
    for name, code, n in layout(msgid):
        v = getattr(m, name)
        if code == "s":
            v = v.encode() if isinstance(v, str) else bytes(v).rstrip(b"\0")
        elif n:
            v = tuple(v)
        out[name] = v
    return out


def enc(v: Any) -> Any:
    if isinstance(v, float):
        return {"d": struct.pack("<d", v).hex()}
    if isinstance(v, (bytes, bytearray)):
        return {"b": bytes(v).hex()}
    if isinstance(v, (tuple, list)):
        return [enc(x) for x in v]
    return v


def dec(v: Any) -> Any:
    if isinstance(v, dict):
        if "d" in v:
            return struct.unpack("<d", bytes.fromhex(v["d"]))[0]
        return bytes.fromhex(v["b"])
    if isinstance(v, list):
        return tuple(dec(x) for x in v)
    return v


class MicroPythonDriver:
    """Client for tests/protocol/mp_driver.py running under the real MicroPython interpreter."""

    def __init__(self, exe: str) -> None:
        self.proc = subprocess.Popen(
            [exe, "-X", "heapsize=16M", str(HERE / "mp_driver.py"), str(ROOT)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )

    def __call__(self, **req: Any) -> dict:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            err = self.proc.stderr.read() if self.proc.stderr else ""
            raise RuntimeError("micropython driver died: " + err)
        rep = json.loads(line)
        if "exception" in rep:
            raise AssertionError("exception under MicroPython: " + rep["exception"])
        return rep

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                assert self.proc.stdin is not None
                self.proc.stdin.write('{"op": "quit"}\n')
                self.proc.stdin.close()
            except OSError:
                pass
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

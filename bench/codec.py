"""Benchmark: protocol.codec decode/encode rate vs pymavlink's parser, under CPython and MicroPython.

Run: .venv/bin/python bench/codec.py [--frames 3000] [--repeat 5]
Prints frames/s (median of repeats) for this codec and for pymavlink on the same frames in the
same run, and the ratio; then the MicroPython unix port's rates for this codec.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from protocol import codec  # noqa: E402
from protocol.dialect import ensure_dialect  # noqa: E402

CHUNK = 64  # bytes per feed(), like a UART read

MP_SCRIPT = r"""
import sys, time, json
sys.path.insert(0, ROOT)
from protocol import codec
data = open(PATH, 'rb').read()
specs = json.loads(open(SPECS).read())
for s in specs:
    for k, v in s[1].items():
        if isinstance(v, str):
            s[1][k] = v.encode()
CH = CHUNK
dec = []
enc = []
for r in range(REPEAT):
    p = codec.Parser()
    mv = memoryview(data)
    n = 0
    t0 = time.ticks_us()
    for i in range(0, len(data), CH):
        p.feed(mv[i:i + CH])
        while p.get() is not None:
            n += 1
    dt = time.ticks_diff(time.ticks_us(), t0) / 1e6
    dec.append(n / dt)
    k = codec.Packer(1, 1)
    t0 = time.ticks_us()
    for name, f in specs:
        k.pack(name, **f)
    dt = time.ticks_diff(time.ticks_us(), t0) / 1e6
    enc.append(len(specs) / dt)
dec.sort(); enc.sort()
print(json.dumps({"decode": dec[len(dec) // 2], "encode": enc[len(enc) // 2], "frames": n}))
"""


def make_specs(n: int, seed: int) -> list[tuple[str, dict]]:
    """A realistic mix of the messages a car link carries, with random values."""
    rng = random.Random(seed)
    out: list[tuple[str, dict]] = []
    for i in range(n):
        r = i % 8
        if r in (0, 1, 2):
            out.append(("TAILBOT_POSE", {"time_usec": rng.getrandbits(40), "x": rng.uniform(-2, 2),
                                         "y": rng.uniform(-2, 2), "theta": rng.uniform(-3, 3),
                                         "vx": rng.uniform(-1, 1), "vy": rng.uniform(-1, 1),
                                         "omega": rng.uniform(-1, 1), "entity": rng.randrange(3), "flags": 1}))
        elif r == 3:
            out.append(("HEARTBEAT", {"type": 10, "autopilot": 0, "base_mode": rng.randrange(256),
                                      "custom_mode": rng.randrange(4), "system_status": 4,
                                      "mavlink_version": 3}))
        elif r == 4:
            out.append(("COMMAND_LONG", {"target_system": 1, "target_component": 1, "command": 400,
                                         "confirmation": 0, "param1": 1.0, "param2": 21196.0,
                                         "param3": rng.random(), "param4": 0.0, "param5": 0.0,
                                         "param6": 0.0, "param7": rng.random()}))
        elif r == 5:
            out.append(("MISSION_ITEM_INT", {"target_system": 1, "target_component": 1, "seq": rng.randrange(10),
                                             "frame": 1, "command": 31000, "current": 0, "autocontinue": 1,
                                             "param1": 0.2, "param2": 0.0, "param3": 10.0, "param4": 0.0,
                                             "x": rng.randrange(-20000, 20000), "y": rng.randrange(-20000, 20000),
                                             "z": 0.0, "mission_type": 0}))
        elif r == 6:
            out.append(("TAILBOT_SCRIPT_STATUS", {"script_id": rng.randrange(1000), "progress": rng.random(),
                                                  "distance": rng.random(), "segment": 1, "n_segments": 3,
                                                  "state": 2, "reason": 0}))
        else:
            out.append(("STATUSTEXT", {"severity": 6, "text": "segment %d done" % rng.randrange(9),
                                       "id": 0, "chunk_seq": 0}))
    return out


def pymavlink_frames(mod, specs: list[tuple[str, dict]]) -> tuple[bytes, list]:
    mav = mod.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = []
    out = bytearray()
    for name, fields in specs:
        f = dict(fields)
        if name == "STATUSTEXT":
            f["text"] = f["text"].encode()
        cls = getattr(mod, "MAVLink_%s_message" % name.lower())
        m = cls(**f)
        msgs.append(m)
        out += m.pack(mav)
        mav.seq = (mav.seq + 1) % 256
    return bytes(out), msgs


def rate(fn, n: int) -> float:
    t0 = time.perf_counter()
    got = fn()
    dt = time.perf_counter() - t0
    assert got == n, (got, n)
    return n / dt


def compare(ours, base, n: int, repeat: int) -> tuple[float, float, float]:
    """Median rates of ours and the baseline, run back to back in each repeat (so load changes on a
    shared machine hit both), and the median of the per-repeat ratios."""
    a, b, r = [], [], []
    for _ in range(repeat):
        x, y = rate(ours, n), rate(base, n)
        a.append(x)
        b.append(y)
        r.append(x / y)
    return statistics.median(a), statistics.median(b), statistics.median(r)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    mod = ensure_dialect()
    specs = make_specs(args.frames, args.seed)
    data, pmsgs = pymavlink_frames(mod, specs)
    n = len(specs)
    chunks = [data[i:i + CHUNK] for i in range(0, len(data), CHUNK)]

    def ours_decode() -> int:
        p = codec.Parser()
        k = 0
        for c in chunks:
            p.feed(c)
            while p.get() is not None:
                k += 1
        return k

    def pm_decode() -> int:
        mav = mod.MAVLink(None)
        mav.robust_parsing = True
        k = 0
        for c in chunks:
            r = mav.parse_buffer(c)
            if r:
                k += len(r)
        return k

    def ours_encode() -> int:
        pk = codec.Packer(1, 1)
        for name, f in specs:
            pk.pack(name, **f)
        return n

    pm_specs = []
    for name, fields in specs:
        f = dict(fields)
        if name == "STATUSTEXT":
            f["text"] = f["text"].encode()
        pm_specs.append((getattr(mod, "MAVLink_%s_message" % name.lower()), f))

    def pm_encode() -> int:
        # Same input as ours: message type and field values -> frame bytes.
        mav = mod.MAVLink(None, srcSystem=1, srcComponent=1)
        for cls, f in pm_specs:
            cls(**f).pack(mav)
        return n

    def pm_pack_only() -> int:
        mav = mod.MAVLink(None, srcSystem=1, srcComponent=1)
        for m in pmsgs:
            m.pack(mav)
        return n

    key = bytes(range(32))
    t_us = 600_000_000_000_000
    stx = mod.MAVLink(None, srcSystem=1, srcComponent=1)
    stx.signing.secret_key, stx.signing.sign_outgoing, stx.signing.timestamp = key, True, t_us // 10
    sdata = b"".join(bytes(cls(**f).pack(stx)) for cls, f in pm_specs)
    schunks = [sdata[i:i + CHUNK] for i in range(0, len(sdata), CHUNK)]

    def ours_decode_signed() -> int:
        p = codec.Parser(signing=codec.Signing(key, clock_us=lambda: t_us))
        k = 0
        for c in schunks:
            p.feed(c)
            while p.get() is not None:
                k += 1
        return k

    def pm_decode_signed() -> int:
        mav = mod.MAVLink(None)
        mav.robust_parsing = True
        mav.signing.secret_key, mav.signing.timestamp = key, t_us // 10
        k = 0
        for c in schunks:
            r = mav.parse_buffer(c)
            if r:
                k += sum(1 for m in r if m._signed)
        return k

    c = {}
    for label, ours, base in (("decode", ours_decode, pm_decode), ("encode", ours_encode, pm_encode),
                              ("pack_only", ours_encode, pm_pack_only),
                              ("decode_signed", ours_decode_signed, pm_decode_signed)):
        c[label], c[label + "_pymavlink"], c[label + "_ratio"] = compare(ours, base, n, args.repeat)
    res = {"cpython": c}
    mp = shutil.which("micropython") or str(Path(sys.executable).parent / "micropython")
    if os.path.exists(mp):
        with tempfile.TemporaryDirectory() as tmp:
            dpath = Path(tmp) / "frames.bin"
            dpath.write_bytes(data)
            spath = Path(tmp) / "specs.json"
            spath.write_text(json.dumps(specs))
            script = Path(tmp) / "mpbench.py"
            script.write_text("ROOT=%r\nPATH=%r\nSPECS=%r\nCHUNK=%d\nREPEAT=%d\n" % (
                str(ROOT), str(dpath), str(spath), CHUNK, args.repeat) + MP_SCRIPT)
            r = subprocess.run([mp, "-X", "heapsize=64M", str(script)], capture_output=True, text=True, timeout=600)
            if r.returncode != 0:
                print("micropython failed:\n" + r.stderr + r.stdout, file=sys.stderr)
            else:
                res["micropython"] = json.loads(r.stdout.strip().splitlines()[-1])
    print("frames: %d (%d bytes, fed in %d-byte chunks), median of %d runs" % (n, len(data), CHUNK, args.repeat))
    for label, text in (("decode", "decode"), ("encode", "encode (name + values -> bytes)"),
                        ("pack_only", "encode vs pymavlink pack() of prebuilt objects"),
                        ("decode_signed", "decode signed + verify")):
        print("CPython  %-48s codec %8.0f/s  pymavlink %8.0f/s  ratio %.2fx" % (
            text, c[label], c[label + "_pymavlink"], c[label + "_ratio"]))
    print("pymavlink uses fastcrc (C CRC): %s" % (getattr(mod, "mcrf4xx", None) is not None))
    if "micropython" in res:
        m = res["micropython"]
        print("MicroPython unix decode: codec %9.0f frames/s  (%.2fx CPython pymavlink; target >= 5000)" % (
            m["decode"], m["decode"] / c["decode_pymavlink"]))
        print("MicroPython unix encode: codec %9.0f frames/s  (%.2fx CPython pymavlink)" % (
            m["encode"], m["encode"] / c["encode_pymavlink"]))
    else:
        print("MicroPython: not available")
    return 0


if __name__ == "__main__":
    sys.exit(main())

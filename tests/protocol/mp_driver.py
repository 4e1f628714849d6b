# MicroPython driver for the protocol cross-tests: one JSON request per stdin line, one JSON reply
# per stdout line. Runs protocol/codec.py, messages.py and script.py under the real interpreter.
# Usage: micropython tests/protocol/mp_driver.py REPO_ROOT
# Values: floats travel as {"d": hex of '<d'}, bytes as {"b": hex}, so nothing is lost in JSON.
import sys

sys.path.insert(0, sys.argv[1])

import json  # noqa: E402
import struct  # noqa: E402
from binascii import hexlify, unhexlify  # noqa: E402

from protocol import codec, messages, script  # noqa: E402


def enc(v):
    if isinstance(v, float):
        return {"d": hexlify(struct.pack("<d", v)).decode()}
    if isinstance(v, (bytes, bytearray)):
        return {"b": hexlify(v).decode()}
    if isinstance(v, (tuple, list)):
        return [enc(x) for x in v]
    return v


def dec(v):
    if isinstance(v, dict):
        if "d" in v:
            return struct.unpack("<d", unhexlify(v["d"]))[0]
        return unhexlify(v["b"])
    if isinstance(v, list):
        return [dec(x) for x in v]
    return v


def signing(req):
    key = req.get("key")
    if key is None:
        return None
    ts = req.get("clock_us", 0)
    acc = req.get("accept_unsigned", False)
    return codec.Signing(unhexlify(key), link_id=req.get("link_id", 0), accept_unsigned=acc,
                         clock_us=lambda: ts)


def handle(req, state):
    op = req["op"]
    if op == "decode":
        name = req.get("parser", "default")
        p = state.get(name)
        if p is None or req.get("new"):
            p = codec.Parser(signing=signing(req))
            state[name] = p
        data = unhexlify(req["hex"])
        ch = req.get("chunk", 0) or len(data) or 1
        mv = memoryview(data)
        out = []
        for i in range(0, len(data), ch):
            p.feed(mv[i:i + ch])
            while True:
                m = p.get()
                if m is None:
                    break
                out.append({"msgid": m.msgid, "name": m.name, "sysid": m.sysid, "compid": m.compid,
                            "seq": m.seq, "signed": m.signed, "link_id": m.link_id,
                            "fields": dict((k, enc(v)) for k, v in m.fields.items())})
        return {"msgs": out, "stats": p.stats}
    if op == "encode":
        name = req.get("packer", "default")
        k = state.get("k:" + name)
        if k is None or req.get("new"):
            k = codec.Packer(req.get("sysid", 1), req.get("compid", 1), signing=signing(req))
            state["k:" + name] = k
        if "seq" in req:
            k.seq = req["seq"]
        fields = dict((f, dec(v)) for f, v in req["fields"].items())
        try:
            frame = k.pack(req["name"], **fields)
        except ValueError as exc:
            return {"error": str(exc)}
        return {"hex": hexlify(frame).decode()}
    if op == "script":
        s = req["script"]
        try:
            segs = [script.Segment(*[dec(x) for x in seg]) for seg in s["segments"]]
            sc = script.Script(s["id"], segs, target=s.get("target", -1), role=s.get("role", 0))
            items = script.to_mission_items(sc)
            back = script.from_mission_items(items)
        except ValueError as exc:
            return {"error": str(exc)}
        return {"items": [dict((k, enc(v)) for k, v in it.items()) for it in items], "same": back == sc}
    if op == "from_items":
        items = [dict((k, dec(v)) for k, v in it.items()) for it in req["items"]]
        try:
            sc = script.from_mission_items(items)
        except ValueError as exc:
            return {"error": str(exc)}
        return {"id": sc.script_id, "n": len(sc.segments), "target": sc.target, "role": sc.role,
                "segments": [[s.kind, enc(s.speed), s.end, enc(s.timeout), enc(s.arg), enc(s.x), enc(s.y),
                              enc(s.z)] for s in sc.segments]}
    if op == "alloc":
        # Heap bytes allocated while parsing: garbage (must not grow per byte) and frames.
        import gc

        garbage = unhexlify(req["garbage"])
        frames = unhexlify(req["frames"])
        p = codec.Parser()
        chunks = [memoryview(garbage)[i:i + 1000] for i in range(0, len(garbage), 1000)]
        gc.collect()
        gc.disable()
        a0 = gc.mem_alloc()
        for c in chunks:
            p.feed(c)
        a1 = gc.mem_alloc()
        p.feed(frames)
        n = 0
        while p.get() is not None:
            n += 1
        a2 = gc.mem_alloc()
        gc.enable()
        return {"garbage_bytes": len(garbage), "garbage_alloc": a1 - a0, "frames": n, "frames_alloc": a2 - a1,
                "stats": p.stats}
    if op == "info":
        return {"impl": sys.implementation.name, "n_messages": len(messages.MESSAGES)}
    return {"error": "unknown op %s" % op}


def main():
    state = {}
    while True:
        line = sys.stdin.readline()
        if not line:
            break
        line = line.strip()
        if not line:
            continue
        req = json.loads(line)
        if req.get("op") == "quit":
            break
        try:
            rep = handle(req, state)
        except Exception as exc:  # report, keep serving: the test decides
            rep = {"exception": "%s: %s" % (type(exc).__name__, exc)}
        sys.stdout.write(json.dumps(rep) + "\n")
        try:
            sys.stdout.flush()
        except AttributeError:
            pass


main()

"""`tailbot view RUN_DIR --export FILE.mcap`: the run as MCAP with Foxglove's well-known schemas.

Why: Foxglove is the viewer robotics labs already use; with its own schemas (written by the
`foxglove-sdk` package, protobuf-encoded) any run opens there with no plugin. Channels:
  /scene/arena     SceneUpdate  walls, obstacles, goals (with radii), floor markers (once)
  /scene/entities  SceneUpdate  every car (cube) and object (cylinder, id and labels) per pose record
  /poses/<id>      PoseInFrame  each entity's recorded pose, frame "arena"
  /plan            SceneUpdate  the planned object path and its particle spread, per `plan` record
  /log             Log          every event record (faults, replans, stops) as a log line
  /mavlink         Log          every raw MAVLink frame of run.tlog (message name, hex of the frame)
Time: run time t is written as the tlog's first frame time + t (or t alone without a tlog).
The HIL's true chain links are not in a run's records, so they are not exported.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from groundstation.errors import BadInput

WARN_KINDS = ("fault", "fail", "lost", "stop", "interrupt", "emergency", "refused")


def _imports() -> tuple[Any, Any, Any]:
    try:
        import foxglove
        import foxglove.channels as ch
        import foxglove.messages as fm
    except ImportError:
        raise BadInput("--export .mcap needs the foxglove-sdk package: pip install 'tailbot[mcap]'") from None
    return foxglove, ch, fm


def _ns(base_ns: int, t: float) -> int:
    return base_ns + int(round(t * 1e9))


def _tlog_base(folder: Path) -> int:
    import struct

    try:
        with open(folder / "run.tlog", "rb") as f:
            head = f.read(8)
    except OSError:
        return 0
    return struct.unpack(">Q", head)[0] * 1000 if len(head) == 8 else 0


def export_mcap(scene: dict[str, Any], doc: dict[str, Any], path: str | Path) -> dict[str, int]:
    """Write the MCAP; returns messages per topic."""
    foxglove, ch, fm = _imports()
    path = Path(path)
    if not path.parent.is_dir():
        raise BadInput(f"--export {path}: folder {path.parent} does not exist; create it or choose another path")
    if path.exists():
        raise BadInput(f"--export {path} exists and exports are never overwritten; name a new file")
    folder = Path(doc["folder"])
    base = _tlog_base(folder)
    counts: dict[str, int] = {}

    def stamp(t: float) -> Any:
        ns = _ns(base, t)
        return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)

    def pose(x: float, y: float, th: float, z: float = 0.0) -> Any:
        return fm.Pose(position=fm.Vector3(x=x, y=y, z=z),
                       orientation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2)))

    def colour(r: float, g: float, b: float, a: float = 1.0) -> Any:
        return fm.Color(r=r, g=g, b=b, a=a)

    def line(points: list[Any], rgb: tuple[float, float, float], loop: bool = True, thick: float = 0.02) -> Any:
        return fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineLoop if loop else fm.LinePrimitiveLineType.LineStrip,
                                pose=pose(0, 0, 0), thickness=thick, scale_invariant=False,
                                points=[fm.Point3(x=float(p[0]), y=float(p[1]), z=0.0) for p in points],
                                color=colour(*rgb))

    def circle(cx: float, cy: float, r: float, n: int = 48) -> list[tuple[float, float]]:
        return [(cx + r * math.cos(2 * math.pi * k / n), cy + r * math.sin(2 * math.pi * k / n)) for k in range(n)]

    ctx = foxglove.Context()
    writer = foxglove.open_mcap(str(path), context=ctx)
    try:
        arena_ch = ch.SceneUpdateChannel("/scene/arena", context=ctx)
        ent_ch = ch.SceneUpdateChannel("/scene/entities", context=ctx)
        plan_ch = ch.SceneUpdateChannel("/plan", context=ctx)
        log_ch = ch.LogChannel("/log", context=ctx)
        mav_ch = ch.LogChannel("/mavlink", context=ctx)
        pose_chs: dict[str, Any] = {}

        def put(channel: Any, topic: str, msg: Any, t: float) -> None:
            channel.log(msg, log_time=_ns(base, t))
            counts[topic] = counts.get(topic, 0) + 1

        w, h = scene["arena"]["size"]
        t0 = doc["frames"][0]["t"] if doc["frames"] else 0.0
        statics = [fm.SceneEntity(timestamp=stamp(0.0), frame_id="arena", id="walls",
                                  lines=[line([(-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)],
                                              (0.2, 0.2, 0.2))])]
        for i, poly in enumerate(scene["arena"]["obstacles"]):
            statics.append(fm.SceneEntity(timestamp=stamp(0.0), frame_id="arena", id=f"obstacle{i}",
                                          lines=[line(poly, (0.4, 0.4, 0.4))]))
        for g in scene["goals"]:
            statics.append(fm.SceneEntity(
                timestamp=stamp(0.0), frame_id="arena", id=f"goal/{g['id']}",
                lines=[line(circle(g["position"][0], g["position"][1], g["radius"]), (0.2, 0.7, 0.2))],
                texts=[fm.TextPrimitive(pose=pose(g["position"][0], g["position"][1], 0.0, 0.05), billboard=True,
                                        font_size=14.0, scale_invariant=True, color=colour(0.1, 0.5, 0.1),
                                        text=g["id"])]))
        for m in scene["markers"]:
            statics.append(fm.SceneEntity(
                timestamp=stamp(0.0), frame_id="arena", id=f"marker/{m['id']}",
                cubes=[fm.CubePrimitive(pose=pose(m["position"][0], m["position"][1], 0.0, 0.001),
                                        size=fm.Vector3(x=m["size"], y=m["size"], z=0.002),
                                        color=colour(0.1, 0.1, 0.1))]))
        put(arena_ch, "/scene/arena", fm.SceneUpdate(entities=statics), min(0.0, t0))

        cars = {c["id"] for c in scene["cars"]}
        objs = {o["id"]: o for o in scene["objects"]}
        for fr in doc["frames"]:
            t = fr["t"]
            ents = []
            for eid, (x, y, th) in fr["poses"].items():
                if eid not in pose_chs:
                    pose_chs[eid] = ch.PoseInFrameChannel(f"/poses/{eid}", context=ctx)
                put(pose_chs[eid], f"/poses/{eid}", fm.PoseInFrame(timestamp=stamp(t), frame_id="arena",
                                                                   pose=pose(x, y, th)), t)
                o = objs.get(eid)
                label = eid + (f" [{', '.join(o['labels'])}]" if o and o.get("labels") else "")
                text = fm.TextPrimitive(pose=pose(x, y, 0.0, 0.15), billboard=True, font_size=12.0,
                                        scale_invariant=True, color=colour(0, 0, 0), text=label)
                if eid in cars or o is None:
                    ents.append(fm.SceneEntity(timestamp=stamp(t), frame_id="arena", id=f"car/{eid}", texts=[text],
                                               cubes=[fm.CubePrimitive(pose=pose(x, y, th, 0.05),
                                                                       size=fm.Vector3(x=0.3, y=0.2, z=0.1),
                                                                       color=colour(0.12, 0.35, 0.8))]))
                else:
                    d = 2 * float(o.get("size", 0.075))
                    ents.append(fm.SceneEntity(timestamp=stamp(t), frame_id="arena", id=f"object/{eid}", texts=[text],
                                               cylinders=[fm.CylinderPrimitive(pose=pose(x, y, th, 0.04),
                                                                               size=fm.Vector3(x=d, y=d, z=0.08),
                                                                               bottom_scale=1.0, top_scale=1.0,
                                                                               color=colour(0.85, 0.2, 0.2))]))
            put(ent_ch, "/scene/entities", fm.SceneUpdate(entities=ents), t)

        for e in doc["events"]:
            t = float(e.get("t", 0.0))
            if e.get("kind") == "plan" and isinstance(e.get("plan"), dict):
                prims = e["plan"].get("primitives") or []
                pts = [prims[0]["object_before"]] + [p["object_after"] for p in prims] if prims else []
                lines = [line(pts, (0.48, 0.12, 0.63), loop=False)] if len(pts) > 1 else []
                for p in prims:
                    s = p.get("spread") or [0.0, 0.0]
                    a = p["object_after"]
                    lines.append(line([(a[0] + max(s[0], 0.01) * math.cos(2 * math.pi * k / 32),
                                        a[1] + max(s[1], 0.01) * math.sin(2 * math.pi * k / 32)) for k in range(32)],
                                      (0.48, 0.12, 0.63), thick=0.01))
                put(plan_ch, "/plan", fm.SceneUpdate(entities=[fm.SceneEntity(
                    timestamp=stamp(t), frame_id="arena", id="plan", lines=lines,
                    metadata=[fm.KeyValuePair(key="primitives", value=" ".join(p["name"] for p in prims))])]), t)
            rest = {k: v for k, v in e.items() if k not in ("t", "kind", "plan")}
            kind = str(e.get("kind"))
            level = fm.LogLevel.Warning if any(w in kind for w in WARN_KINDS) else fm.LogLevel.Info
            put(log_ch, "/log", fm.Log(timestamp=stamp(t), level=level, name="tailbot",
                                       message=f"{kind} {json.dumps(rest, separators=(',', ':'))}"), t)

        for ns, name, raw in _tlog_frames(folder):
            mav_ch.log(fm.Log(timestamp=fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000),
                              level=fm.LogLevel.Debug, name="mavlink", message=f"{name} {raw.hex()}"), log_time=ns)
            counts["/mavlink"] = counts.get("/mavlink", 0) + 1
    finally:
        writer.close()
    return counts


def _tlog_frames(folder: Path):
    """(UNIX ns, message name, raw frame) of every MAVLink frame in run.tlog (none without one)."""
    tlog = folder / "run.tlog"
    if not tlog.is_file():
        return
    from pymavlink import mavutil

    from protocol.dialect import ensure_dialect

    ensure_dialect()
    log = mavutil.mavlink_connection(str(tlog), dialect="tailbot")
    while (m := log.recv_match()) is not None:
        if m.get_type() == "BAD_DATA":
            continue
        yield int(round(m._timestamp * 1e9)), m.get_type(), bytes(m.get_msgbuf())

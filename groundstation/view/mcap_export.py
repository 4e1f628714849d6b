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
    ctx = foxglove.Context()
    writer = foxglove.open_mcap(str(path), context=ctx)
    try:
        out = _Scene(ch, fm, ctx, _tlog_base(folder))
        out.arena(scene, doc["frames"][0]["t"] if doc["frames"] else 0.0)
        out.entities(scene, doc["frames"])
        out.events(doc["events"])
        out.mavlink(folder)
    finally:
        writer.close()
    return out.counts


class _Scene:
    """The channels of one export and the Foxglove primitives they are drawn with."""

    def __init__(self, ch: Any, fm: Any, ctx: Any, base: int):
        self.ch, self.fm, self.ctx, self.base = ch, fm, ctx, base
        self.counts: dict[str, int] = {}
        self.arena_ch = ch.SceneUpdateChannel("/scene/arena", context=ctx)
        self.ent_ch = ch.SceneUpdateChannel("/scene/entities", context=ctx)
        self.plan_ch = ch.SceneUpdateChannel("/plan", context=ctx)
        self.log_ch = ch.LogChannel("/log", context=ctx)
        self.mav_ch = ch.LogChannel("/mavlink", context=ctx)
        self.pose_chs: dict[str, Any] = {}

    # ------------------------------------------------------------------------------- primitives
    def stamp(self, t: float) -> Any:
        ns = _ns(self.base, t)
        return self.fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)

    def pose(self, x: float, y: float, th: float, z: float = 0.0) -> Any:
        fm = self.fm
        return fm.Pose(position=fm.Vector3(x=x, y=y, z=z),
                       orientation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2)))

    def colour(self, r: float, g: float, b: float, a: float = 1.0) -> Any:
        return self.fm.Color(r=r, g=g, b=b, a=a)

    def line(self, points: list[Any], rgb: tuple[float, float, float], loop: bool = True, thick: float = 0.02) -> Any:
        fm = self.fm
        return fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineLoop if loop else fm.LinePrimitiveLineType.LineStrip,
                                pose=self.pose(0, 0, 0), thickness=thick, scale_invariant=False,
                                points=[fm.Point3(x=float(p[0]), y=float(p[1]), z=0.0) for p in points],
                                color=self.colour(*rgb))

    def text(self, x: float, y: float, z: float, size: float, rgb: tuple[float, float, float], text: str) -> Any:
        return self.fm.TextPrimitive(pose=self.pose(x, y, 0.0, z), billboard=True, font_size=size,
                                     scale_invariant=True, color=self.colour(*rgb), text=text)

    def entity(self, t: float, eid: str, **shapes: Any) -> Any:
        return self.fm.SceneEntity(timestamp=self.stamp(t), frame_id="arena", id=eid, **shapes)

    def put(self, channel: Any, topic: str, msg: Any, t: float) -> None:
        channel.log(msg, log_time=_ns(self.base, t))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    # ---------------------------------------------------------------------------------- topics
    def arena(self, scene: dict[str, Any], t0: float) -> None:
        """/scene/arena once: walls, obstacles, goals with their radii and labels, floor markers."""
        fm = self.fm
        w, h = scene["arena"]["size"]
        statics = [self.entity(0.0, "walls", lines=[self.line(
            [(-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)], (0.2, 0.2, 0.2))])]
        for i, poly in enumerate(scene["arena"]["obstacles"]):
            statics.append(self.entity(0.0, f"obstacle{i}", lines=[self.line(poly, (0.4, 0.4, 0.4))]))
        for g in scene["goals"]:
            gx, gy = g["position"][0], g["position"][1]
            statics.append(self.entity(0.0, f"goal/{g['id']}",
                                       lines=[self.line(_circle(gx, gy, g["radius"]), (0.2, 0.7, 0.2))],
                                       texts=[self.text(gx, gy, 0.05, 14.0, (0.1, 0.5, 0.1), g["id"])]))
        for m in scene["markers"]:
            statics.append(self.entity(0.0, f"marker/{m['id']}", cubes=[fm.CubePrimitive(
                pose=self.pose(m["position"][0], m["position"][1], 0.0, 0.001),
                size=fm.Vector3(x=m["size"], y=m["size"], z=0.002), color=self.colour(0.1, 0.1, 0.1))]))
        self.put(self.arena_ch, "/scene/arena", fm.SceneUpdate(entities=statics), min(0.0, t0))

    def entities(self, scene: dict[str, Any], frames: list[dict[str, Any]]) -> None:
        """/poses/<id> and /scene/entities per pose record: cars as cubes, objects as labelled cylinders."""
        fm = self.fm
        cars = {c["id"] for c in scene["cars"]}
        objs = {o["id"]: o for o in scene["objects"]}
        for fr in frames:
            t = fr["t"]
            ents = []
            for eid, (x, y, th) in fr["poses"].items():
                if eid not in self.pose_chs:
                    self.pose_chs[eid] = self.ch.PoseInFrameChannel(f"/poses/{eid}", context=self.ctx)
                self.put(self.pose_chs[eid], f"/poses/{eid}",
                         fm.PoseInFrame(timestamp=self.stamp(t), frame_id="arena", pose=self.pose(x, y, th)), t)
                o = objs.get(eid)
                label = eid + (f" [{', '.join(o['labels'])}]" if o and o.get("labels") else "")
                text = self.text(x, y, 0.15, 12.0, (0, 0, 0), label)
                if eid in cars or o is None:
                    ents.append(self.entity(t, f"car/{eid}", texts=[text], cubes=[fm.CubePrimitive(
                        pose=self.pose(x, y, th, 0.05), size=fm.Vector3(x=0.3, y=0.2, z=0.1),
                        color=self.colour(0.12, 0.35, 0.8))]))
                else:
                    d = 2 * float(o.get("size", 0.075))
                    ents.append(self.entity(t, f"object/{eid}", texts=[text], cylinders=[fm.CylinderPrimitive(
                        pose=self.pose(x, y, th, 0.04), size=fm.Vector3(x=d, y=d, z=0.08), bottom_scale=1.0,
                        top_scale=1.0, color=self.colour(0.85, 0.2, 0.2))]))
            self.put(self.ent_ch, "/scene/entities", fm.SceneUpdate(entities=ents), t)

    def events(self, events: list[dict[str, Any]]) -> None:
        """/log for every event record (warnings for faults and stops); /plan for each `plan` record."""
        fm = self.fm
        for e in events:
            t = float(e.get("t", 0.0))
            if e.get("kind") == "plan" and isinstance(e.get("plan"), dict):
                self.plan(t, e["plan"].get("primitives") or [])
            rest = {k: v for k, v in e.items() if k not in ("t", "kind", "plan")}
            kind = str(e.get("kind"))
            level = fm.LogLevel.Warning if any(w in kind for w in WARN_KINDS) else fm.LogLevel.Info
            self.put(self.log_ch, "/log", fm.Log(timestamp=self.stamp(t), level=level, name="tailbot",
                                                 message=f"{kind} {json.dumps(rest, separators=(',', ':'))}"), t)

    def plan(self, t: float, prims: list[dict[str, Any]]) -> None:
        """The planned object path and an ellipse of each primitive's predicted spread."""
        fm = self.fm
        purple = (0.48, 0.12, 0.63)
        pts = [prims[0]["object_before"]] + [p["object_after"] for p in prims] if prims else []
        lines = [self.line(pts, purple, loop=False)] if len(pts) > 1 else []
        for p in prims:
            s = p.get("spread") or [0.0, 0.0]
            a = p["object_after"]
            lines.append(self.line([(a[0] + max(s[0], 0.01) * math.cos(2 * math.pi * k / 32),
                                     a[1] + max(s[1], 0.01) * math.sin(2 * math.pi * k / 32)) for k in range(32)],
                                   purple, thick=0.01))
        names = " ".join(p["name"] for p in prims)
        self.put(self.plan_ch, "/plan", fm.SceneUpdate(entities=[self.entity(
            t, "plan", lines=lines, metadata=[fm.KeyValuePair(key="primitives", value=names)])]), t)

    def mavlink(self, folder: Path) -> None:
        """/mavlink: every raw frame of run.tlog at its own receive time."""
        fm = self.fm
        for ns, name, raw in _tlog_frames(folder):
            self.mav_ch.log(fm.Log(timestamp=fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000),
                                   level=fm.LogLevel.Debug, name="mavlink", message=f"{name} {raw.hex()}"), log_time=ns)
            self.counts["/mavlink"] = self.counts.get("/mavlink", 0) + 1


def _circle(cx: float, cy: float, r: float, n: int = 48) -> list[tuple[float, float]]:
    return [(cx + r * math.cos(2 * math.pi * k / n), cy + r * math.sin(2 * math.pi * k / n)) for k in range(n)]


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

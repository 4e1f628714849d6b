"""Read a .tlog back and summarise it: message counts, systems, duration, uploads, commands, faults."""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from groundstation.errors import BadInput
from groundstation.fleet.link import dialect_name
from groundstation.fleet.wire import COMMAND_RESULTS, MAV_TYPE_GCS, MISSION_RESULTS, SCRIPT_STATES


def read_tlog(path: str | Path) -> list[tuple[float, Any]]:
    """(timestamp s, pymavlink message) for every frame pymavlink can parse, up to the last one."""
    p = Path(path)
    if p.is_dir():
        raise BadInput(f"{p} is a folder; give the run.tlog inside it")
    if not p.is_file():
        raise BadInput(f"tlog {p} does not exist; give the run.tlog of a run folder")
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(p), dialect=dialect_name(), robust_parsing=True)
    out = []
    try:
        while True:
            m = conn.recv_msg()
            if m is None:
                break
            out.append((float(getattr(m, "_timestamp", 0.0) or 0.0), m))
    finally:
        conn.close()
    return out


def heartbeat_gaps(msgs: list[tuple[float, Any]]) -> dict[str, dict[str, Any]]:
    """Per link (the tlog stamp's low 2 bits, `msg._link`): the GCS heartbeats sent and the largest
    gap between two of them, with when it began (s from the log's first record).

    Why: the cars' GCS failsafe (FS_GCS_TIMEOUT, 1 s) trips on exactly this gap; a run must keep it
    well below (issue 30: <= 0.5 s over a whole run)."""
    t0 = msgs[0][0] if msgs else 0.0
    last: dict[int, float] = {}
    out: dict[int, dict[str, Any]] = {}
    for t, m in msgs:
        if m.get_type() != "HEARTBEAT" or int(getattr(m, "type", -1)) != MAV_TYPE_GCS:
            continue
        link = int(getattr(m, "_link", 0) or 0)
        g = out.setdefault(link, {"count": 0, "max_gap_s": 0.0, "at_s": None})
        g["count"] += 1
        if link in last and t - last[link] > g["max_gap_s"]:
            g["max_gap_s"], g["at_s"] = round(t - last[link], 3), round(last[link] - t0, 3)
        last[link] = t
    return {str(k): v for k, v in sorted(out.items())}


def max_heartbeat_gap(path: str | Path) -> float:
    """The largest gap (s) between GCS heartbeats on any one link of a tlog (0 with under two)."""
    gaps = heartbeat_gaps(read_tlog(path))
    return max((g["max_gap_s"] for g in gaps.values()), default=0.0)


def summarize(path: str | Path) -> dict[str, Any]:
    """Everything `tailbot log` prints, as one JSON-able dict."""
    msgs = read_tlog(path)
    good = [m for _, m in msgs if m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN")]
    if Path(path).stat().st_size > 0 and not good:
        raise BadInput(f"{path} holds no valid MAVLink frames; is it a .tlog (8-byte timestamp + frame)?")
    counts: Counter[str] = Counter()
    systems: dict[int, Counter[str]] = defaultdict(Counter)
    uploads: list[dict[str, Any]] = []
    commands: Counter[str] = Counter()
    acks: Counter[str] = Counter()
    scripts: dict[int, dict[str, Any]] = {}
    faults: list[dict[str, Any]] = []
    texts: list[str] = []
    signed = 0
    t0 = msgs[0][0] if msgs else 0.0
    current: dict[int, dict[str, Any]] = {}     # car sysid -> its upload in progress
    for t, m in msgs:
        name = m.get_type()
        counts[name] += 1
        if name == "BAD_DATA":
            continue
        src = m.get_srcSystem()
        systems[src][name] += 1
        buf = m.get_msgbuf()
        if len(buf) > 2 and buf[0] == 0xFD and buf[2] & 0x01:     # MAVLink 2 incompat flag "signed"
            signed += 1
        if name == "MISSION_COUNT":
            current[m.target_system] = u = {"t": round(t - t0, 3), "to": m.target_system, "count": m.count,
                                            "items_sent": 0, "result": None}
            if uploads and uploads[-1].get("to") == m.target_system and uploads[-1]["result"] is None \
                    and uploads[-1]["count"] == m.count:
                u.update(script_id=uploads[-1].get("script_id"), restarts=uploads[-1].get("restarts", 0) + 1,
                         items_sent=uploads[-1]["items_sent"], t=uploads[-1]["t"])
                uploads[-1] = u                 # a restarted transaction of the same upload
            else:
                uploads.append(u)
        elif name == "MISSION_ITEM_INT" and m.target_system in current:
            u = current[m.target_system]
            u["items_sent"] += 1
            if m.seq == 0 and m.command == 31020:
                u["script_id"] = int(m.param1)
        elif name == "MISSION_ACK" and src in current:
            current[src]["result"] = MISSION_RESULTS.get(m.type, str(m.type))
        elif name == "COMMAND_LONG":
            commands[str(m.command)] += 1
        elif name == "COMMAND_ACK":
            acks[f"{m.command}:{COMMAND_RESULTS.get(m.result, m.result)}"] += 1
        elif name == "TAILBOT_SCRIPT_STATUS":
            scripts[int(m.script_id)] = {"sysid": m.get_srcSystem(),
                                         "state": SCRIPT_STATES[m.state] if m.state < len(SCRIPT_STATES) else m.state,
                                         "segment": m.segment, "n_segments": m.n_segments,
                                         "progress": round(float(m.progress), 3), "reason": m.reason}
        elif name == "TAILBOT_FAULT":
            faults.append({"t": round(t - t0, 3), "sysid": src, "code": m.code, "detail": m.detail})
        elif name == "STATUSTEXT":
            text = m.text.decode(errors="replace") if isinstance(m.text, bytes) else m.text
            texts.append(f"[{m.get_srcSystem()}] {text}")
    times = [t for t, _ in msgs]
    return {
        "file": str(path),
        "messages": sum(counts.values()),
        "duration_s": round(max(times) - min(times), 3) if times else 0.0,
        "start_unix": min(times) if times else None,
        "counts": dict(sorted(counts.items())),
        "systems": {str(s): {"messages": sum(c.values()), "types": dict(sorted(c.items()))}
                    for s, c in sorted(systems.items())},
        "signed_frames": signed,
        "uploads": uploads,
        "commands": dict(commands),
        "command_acks": dict(acks),
        "scripts": {str(k): v for k, v in scripts.items()},
        "faults": faults,
        "gcs_heartbeats": heartbeat_gaps(msgs),
        "statustext": texts[-20:],
    }

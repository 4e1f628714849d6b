"""Read a .tlog back and summarise it: message counts, systems, duration, uploads, commands, faults."""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from groundstation.errors import BadInput
from groundstation.fleet.link import dialect_name
from groundstation.fleet.wire import COMMAND_RESULTS, MISSION_RESULTS, SCRIPT_STATES


def read_tlog(path: str | Path) -> list[tuple[float, Any]]:
    """(timestamp s, pymavlink message) for every frame pymavlink can parse, up to the last one."""
    p = Path(path)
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


def summarize(path: str | Path) -> dict[str, Any]:
    """Everything `tailbot log` prints, as one JSON-able dict."""
    msgs = read_tlog(path)
    if Path(path).stat().st_size > 0 and not msgs:
        raise BadInput(f"{path} holds no MAVLink frames; is it a .tlog (8-byte timestamp + frame)?")
    counts: Counter[str] = Counter()
    systems: dict[int, Counter[str]] = defaultdict(Counter)
    uploads: list[dict[str, Any]] = []
    commands: Counter[str] = Counter()
    acks: Counter[str] = Counter()
    scripts: dict[int, dict[str, Any]] = {}
    faults: list[dict[str, Any]] = []
    texts: list[str] = []
    signed = 0
    for t, m in msgs:
        name = m.get_type()
        counts[name] += 1
        if name == "BAD_DATA":
            continue
        systems[m.get_srcSystem()][name] += 1
        if getattr(m, "_signed", False):
            signed += 1
        if name == "MISSION_COUNT":
            uploads.append({"t": t, "to": m.target_system, "count": m.count, "items_sent": 0, "result": None})
        elif name == "MISSION_ITEM_INT" and uploads:
            uploads[-1]["items_sent"] += 1
            if m.seq == 0 and m.command == 31020:
                uploads[-1]["script_id"] = int(m.param1)
        elif name == "MISSION_ACK" and uploads:
            uploads[-1]["result"] = MISSION_RESULTS.get(m.type, str(m.type))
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
            faults.append({"t": t, "sysid": m.get_srcSystem(), "code": m.code, "detail": m.detail})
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
        "statustext": texts[-20:],
    }

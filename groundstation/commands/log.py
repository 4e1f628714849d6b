"""`tailbot log TLOG [--json]`: summarise a telemetry log (message counts, systems, uploads, faults).

Why names: a log that says `400 x3` or `code 2` makes the reader look the numbers up in the XML.
The names come from the generated pymavlink dialect (protocol/tailbot.xml + common.xml), so every
MAV_CMD, MAV_RESULT and TAILBOT_* enum value prints as its name, custom commands included.
"""

from __future__ import annotations

import argparse
import json
from functools import lru_cache
from pathlib import Path
from typing import Any

from groundstation.errors import BadInput
from groundstation.fleet.tlog import summarize


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("log", help="summarise a .tlog: message counts, systems, duration, uploads, commands, faults")
    p.add_argument("tlog", help="a .tlog file (e.g. runs/<time>/run.tlog)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


@lru_cache(maxsize=1)
def _enums() -> dict[str, dict[int, str]]:
    """Enum name -> {value: entry name} from the Tailbot dialect (common.xml's enums included)."""
    from protocol.dialect import ensure_dialect

    mod = ensure_dialect()
    return {name: {int(v): e.name for v, e in entries.items() if not e.name.endswith("_ENUM_END")}
            for name, entries in mod.enums.items()}


def enum_name(enum: str, value: Any) -> str:
    """`TAILBOT_FAULT_LINK_LOST` for (TAILBOT_FAULT_CODE, 2); the number as text when the enum lacks it."""
    try:
        return _enums().get(enum, {}).get(int(value), str(value))
    except (TypeError, ValueError):
        return str(value)


def named(s: dict[str, Any]) -> dict[str, Any]:
    """The summary with names beside the numbers (new keys only: the numeric keys stay as they were)."""
    s = dict(s)
    s["command_names"] = {k: enum_name("MAV_CMD", k) for k in s["commands"]}
    acks: dict[str, int] = {}
    for k, n in s["command_acks"].items():
        cmd, _, result = k.partition(":")
        acks[f"{enum_name('MAV_CMD', cmd)}:{result}"] = n
    s["command_acks_named"] = acks
    s["faults"] = [{**f, "name": enum_name("TAILBOT_FAULT_CODE", f["code"])} for f in s["faults"]]
    s["scripts"] = {sid: {**st, "reason_name": enum_name("TAILBOT_FAULT_CODE", st["reason"])}
                    for sid, st in s["scripts"].items()}
    return s


def run(args: argparse.Namespace) -> int:
    p = Path(args.tlog)
    if p.is_file() and p.stat().st_size == 0:
        raise BadInput(f"{p} is empty (0 bytes): no MAVLink traffic was recorded; give the run.tlog of a run "
                       "that started (check its summary.json)")
    s = named(summarize(args.tlog))
    if s["messages"] == 0:
        raise BadInput(f"{p} holds no MAVLink frames; is it a .tlog (8-byte timestamp + frame)?")
    if args.json:
        print(json.dumps(s))
        return 0
    print(f"{s['file']}: {s['messages']} messages over {s['duration_s']:.1f} s, "
          f"{len(s['systems'])} system(s), {s['signed_frames']} signed")
    for sysid, info in s["systems"].items():
        top = ", ".join(f"{k} {v}" for k, v in sorted(info["types"].items(), key=lambda kv: -kv[1])[:8])
        print(f"  system {sysid}: {info['messages']} messages ({top})")
    for u in s["uploads"]:
        sid = u.get("script_id", "?")
        print(f"  upload at +{u['t']:.3f} s to {u['to']}: script {sid}, {u['items_sent']} item sends "
              f"for {u['count']} items -> {u['result'] or 'no ACK'}")
    if s["commands"]:
        print("  commands: " + ", ".join(f"{s['command_names'][k]} ({k}) x{v}" for k, v in s["commands"].items()))
        print("  acks: " + ", ".join(f"{k} x{v}" for k, v in s["command_acks_named"].items()))
    for sid, st in s["scripts"].items():
        why = f" ({st['reason_name']})" if st["reason"] else ""
        print(f"  script {sid} on {st['sysid']}: {st['state']}{why} at segment {st['segment']}/{st['n_segments']}")
    for f in s["faults"]:
        print(f"  FAULT at +{f['t']:.3f} s system {f['sysid']}: {f['name']} ({f['code']}) detail {f['detail']}")
    for link, g in s["gcs_heartbeats"].items():
        at = f" (from +{g['at_s']:.3f} s)" if g["at_s"] is not None else ""
        print(f"  GCS heartbeats on link {link}: {g['count']}, largest gap {g['max_gap_s']:.3f} s{at}")
    for t in s["statustext"]:
        print(f"  text {t}")
    return 0

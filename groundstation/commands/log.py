"""`tailbot log TLOG [--json]`: summarise a telemetry log (message counts, systems, uploads, faults)."""

from __future__ import annotations

import argparse
import json

from groundstation.fleet.tlog import summarize


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("log", help="summarise a .tlog: message counts, systems, duration, uploads, faults")
    p.add_argument("tlog", help="a .tlog file (e.g. runs/<time>/run.tlog)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    s = summarize(args.tlog)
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
        print("  commands: " + ", ".join(f"{k} x{v}" for k, v in s["commands"].items()))
        print("  acks: " + ", ".join(f"{k} x{v}" for k, v in s["command_acks"].items()))
    for sid, st in s["scripts"].items():
        print(f"  script {sid} on {st['sysid']}: {st['state']} at segment {st['segment']}/{st['n_segments']}")
    for f in s["faults"]:
        print(f"  FAULT at +{f['t']:.3f} s system {f['sysid']}: code {f['code']} detail {f['detail']}")
    for t in s["statustext"]:
        print(f"  text {t}")
    return 0

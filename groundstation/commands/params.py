"""`tailbot params --link URL [list | get NAME | set NAME VALUE]`: a car's parameters, sets verified."""

from __future__ import annotations

import argparse
import json
import math
import time

from groundstation import cli_args as ca
from groundstation.errors import BadInput, LinkError
from groundstation.fleet.link import CarLink, check_url, read_key_file


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("params", help="list, get or set a car's parameters over MAVLink (sets are verified)")
    p.add_argument("--link", required=True, help="tcp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT or a serial device")
    p.add_argument("--sysid", type=ca.sysid, default=None, help="car system id (default: the first car heard)")
    p.add_argument("--baud", type=ca.positive_int, default=57600, help="serial baud rate (default 57600)")
    p.add_argument("--key-file", type=ca.existing_file, default=None, help="sign the link with this key (see `tailbot keys`)")
    p.add_argument("--timeout", type=ca.positive, default=15.0, help="seconds to wait for the car (default 15)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("action", nargs="?", default="list", choices=["list", "get", "set"])
    p.add_argument("name", nargs="?", help="parameter name (get, set)")
    p.add_argument("value", nargs="?", help="new value (set)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_url(args.link)
    if args.action in ("get", "set") and not args.name:
        raise BadInput(f"`tailbot params {args.action}` needs a parameter NAME")
    value = None
    if args.action == "set":
        if args.value is None:
            raise BadInput("`tailbot params set` needs NAME and VALUE")
        try:
            value = float(args.value)
        except ValueError:
            raise BadInput(f"parameter value {args.value!r} is not a number") from None
        if not math.isfinite(value):
            raise BadInput(f"parameter value {args.value!r} must be finite")
    key = read_key_file(args.key_file) if args.key_file else None
    link = CarLink.open("car", args.link, sysid=args.sysid, key=key, baud=args.baud)
    try:
        return _run(args, link, value)
    finally:
        link.close()


def _run(args: argparse.Namespace, link: CarLink, value: float | None) -> int:
    s = link.session
    clock = time.monotonic
    if not link.run_until(lambda: s.health.heartbeats > 0, args.timeout, clock):
        raise LinkError(f"no heartbeat from a car on {args.link} within {args.timeout:g} s; is it powered and linked?")
    fetch = s.fetch_params(clock())
    link.run_until(lambda: fetch.done, args.timeout, clock)
    if not fetch.ok:
        raise LinkError(f"parameter list from {args.link} incomplete: {fetch.error or 'timed out'}")
    table = s.params.params
    if args.action == "list":
        doc = {k: _f32(p.value) for k, p in sorted(table.items())}
        print(json.dumps(doc) if args.json else "\n".join(f"{k:16s} {v:g}" for k, v in doc.items()))
        return 0
    name = args.name.upper()
    if name not in table:
        close = [k for k in table if k.startswith(name[:3])]
        raise BadInput(f"car has no parameter {name}" + (f"; similar: {', '.join(close[:5])}" if close else "")
                       + "; `tailbot params --link URL list` shows them all")
    if args.action == "get":
        v = _f32(table[name].value)
        print(json.dumps({name: v}) if args.json else f"{name} {v:g}")
        return 0
    assert value is not None
    op = s.set_param(clock(), name, value)
    link.run_until(lambda: op.done, args.timeout, clock)
    if not op.ok:
        raise BadInput(f"set {name}={value:g} not accepted: {op.error or 'timed out'}")
    got = _f32(s.params.params[name].value)
    print(json.dumps({name: got, "verified": True}) if args.json else f"{name} {got:g} (verified)")
    return 0


def _f32(v: float) -> float:
    """Shortest decimal that round-trips the float32 the car stores (0.4, not 0.4000000059604645)."""
    return float(f"{v:.7g}")

"""`tailbot run SCENARIO --link ID=URL ... --source SRC`: a lab run with real cars and an overhead camera.

The same executive, fleet and records as `tailbot sim`; time is the wall clock and poses come from
the tracker on the camera's frames. Ctrl-C or a camera that stops delivering frames stops every car
and still writes the logs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterator, Mapping
from typing import Any

from groundstation.errors import BadInput, CameraError, LinkError
from groundstation.fleet.link import CarLink, check_url, read_key_file
from groundstation.fleet.loop import Fleet
from groundstation.fleet.records import RunRecorder, new_run_dir
from groundstation.mission import goal_errors, plan_summary, prepare, task_success
from groundstation.operator_stop import OperatorStop
from groundstation.scenario import Scenario, load_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="a lab run: real cars over MAVLink links and an overhead camera",
                       description="Plan the scenario's task, then track, dispatch and monitor real cars.")
    p.add_argument("scenario", help="scenario file or shipped name")
    p.add_argument("--link", action="append", default=[], metavar="ID=URL", required=True,
                   help="a car's link, e.g. r1=/dev/ttyUSB0,57600 or r1=udpin:127.0.0.1:14550 (repeat per car)")
    p.add_argument("--source", required=True, help="camera index, video file, image folder or stream URL")
    p.add_argument("--backend", default="aruco", choices=("aruco", "apriltag"), help="tag detector")
    p.add_argument("--key-file", default=None,
                   help="MAVLink signing key (default ~/.config/tailbot/signing.key when it exists; see `tailbot keys`)")
    p.add_argument("--no-sign", action="store_true", help="run unsigned even when a key exists (not recommended)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--out", default=None, help="output folder (new or empty; default runs/<timestamp>)")
    p.add_argument("--max-time", type=float, default=1800.0, help="wall-clock budget in seconds")
    p.add_argument("--connect-timeout", type=float, default=15.0,
                   help="seconds to wait for every car's first heartbeat (default 15)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.set_defaults(func=run)


def wait_for_cars(fleet: Fleet, urls: Mapping[str, str], t0: float, timeout: float) -> None:
    """Poll the links until every car has been heard (its system id adopted), else LinkError."""
    deadline = time.monotonic() + timeout

    def heard(link: CarLink) -> bool:          # a car HEARTBEAT seen and its system id adopted
        return link.session.connected and not link.discover

    while not all(heard(link) for link in fleet.links.values()):
        if time.monotonic() > deadline:
            silent = [c for c, link in fleet.links.items() if not heard(link)]
            fleet.close()
            raise LinkError(f"no heartbeat within {timeout:.0f} s from {', '.join(silent)} "
                            f"({', '.join(urls[c] for c in silent)}): check the radio, the URL and that the car "
                            "is powered")
        fleet.poll(time.monotonic() - t0)
        time.sleep(0.02)


class LiveSysids(Mapping[str, int]):
    """Car id -> MAVLink system id as the sessions know it (adopted from each car's first heartbeat)."""

    def __init__(self, links: Mapping[str, CarLink]) -> None:
        self.links = links

    def __getitem__(self, car: str) -> int:
        return int(self.links[car].session.target[0])

    def __iter__(self) -> Iterator[str]:
        return iter(self.links)

    def __len__(self) -> int:
        return len(self.links)


def lab_key(args: argparse.Namespace) -> bytes | None:
    """`tailbot run`'s --key-file / --no-sign (see signing_key)."""
    return signing_key(args.key_file, args.no_sign)


def signing_key(key_file: str | None, no_sign: bool, who: str = "tailbot run") -> bytes | None:
    """Signing is on by default for lab runs: the given key file, else the default one if it exists."""
    from groundstation.commands.keys import DEFAULT_KEY

    if no_sign:
        return None
    if key_file:
        return read_key_file(key_file)
    path = DEFAULT_KEY.expanduser()
    if path.exists():
        return read_key_file(path)
    print(f"{who}: no signing key (run `tailbot keys new` and reflash the cars); the links are unsigned",
          file=sys.stderr)
    return None


def parse_links(sc: Scenario, specs: list[str]) -> dict[str, str]:
    """`ID=URL` pairs, checked against the scenario's robots and the URL grammar (BadInput)."""
    links: dict[str, str] = {}
    known = {r.id for r in sc.robots}
    for spec in specs:
        car, sep, url = spec.partition("=")
        if not sep or not car or not url:
            raise BadInput(f"--link {spec!r}: expected ID=URL, e.g. r1=udpin:127.0.0.1:14550")
        if car not in known:
            raise BadInput(f"--link {spec!r}: car {car!r} is not in the scenario (robots: {', '.join(sorted(known))})")
        if car in links:
            raise BadInput(f"--link: car {car!r} given twice")
        check_url(url)
        links[car] = url
    missing = known - set(links)
    if missing:
        raise BadInput(f"no --link for {', '.join(sorted(missing))}; give one ID=URL per car in the scenario")
    return links


def run(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    urls = parse_links(sc, args.link)
    key = lab_key(args)
    from groundstation.tracking import Tracker, open_source

    source = open_source(args.source)
    seed = sc.seed if args.seed is None else args.seed
    plan, make = prepare(sc, seed)
    folder = new_run_dir(args.out, base="runs", label=sc.name)
    t0 = time.monotonic()
    res: dict[str, Any]
    with RunRecorder(folder) as rec:
        rec.event(0.0, "plan", scenario=sc.name, seed=seed, plan=plan.to_json())
        links = {car: CarLink.open(car, url, sysid=None, recorder=rec, key=key) for car, url in urls.items()}
        fleet = Fleet(links, recorder=rec)
        wait_for_cars(fleet, urls, t0, args.connect_timeout)
        tracker = Tracker(sc, None, backend=args.backend)
        execu = make(fleet, LiveSysids(links),
                     lambda t, kind, **kw: rec.event(t, kind, **kw))
        out = execu.out
        poses: dict = {}
        try:
            with OperatorStop() as ctrl_c:
                _drive(args, t0, source, tracker, fleet, execu, ctrl_c, rec, poses)
        except CameraError as exc:
            now = time.monotonic() - t0
            fleet.interrupt(now, "camera lost")
            execu._finish(now, False, f"camera lost ({exc}); every car was stopped")
            print(f"tailbot run: camera lost: {exc}; every car was stopped", file=sys.stderr)
        finally:
            fleet.close()
            source.close()
        ok, extra = task_success(sc, out, poses)
        res = {"success": ok, "reason": out.reason, "scenario": sc.name, "seed": seed,
               "objects": {o.id: list(poses[o.id]) for o in sc.objects if o.id in poses},
               "goal_errors": goal_errors(sc, poses), "primitives_executed": out.primitives_executed,
               "planned": plan_summary(sc, plan), "wall_time_s": round(time.monotonic() - t0, 3),
               "out_dir": str(folder), **extra}
        rec.summary(res)
    print(json.dumps(res) if args.json else f"{sc.name}: {'SUCCESS' if ok else 'FAILED'} - {out.reason}; "
          f"records in {folder}")
    return 0 if ok else 1


def _drive(args: argparse.Namespace, t0: float, source: Any, tracker: Any, fleet: Any, execu: Any,
           ctrl_c: OperatorStop, rec: Any, poses: dict) -> None:
    """The wall-clock loop: frame -> tracker -> fleet -> executive, until done, a budget, or Ctrl-C.

    `poses` is updated in place so the caller keeps the last tracked poses even if the camera fails."""
    out = execu.out
    while not out.done:
        now = time.monotonic() - t0
        if ctrl_c.requested:
            fleet.interrupt(now)
            rec.event(now, "interrupted", reason="operator interrupt (Ctrl-C): every car stopped")
            execu._finish(now, False, "interrupted by the operator")
            break
        if now > args.max_time:
            execu._finish(now, False, f"wall-clock budget of {args.max_time:.0f} s used up")
            break
        frame = source.read()
        now = time.monotonic() - t0
        if frame is None:
            fleet.interrupt(now, "camera stream ended")
            execu._finish(now, False, "the camera stream ended; every car was stopped")
            break
        st = tracker.update(frame.image, frame.t)
        poses.clear()
        poses.update(st.poses())
        stopped = {k: bool(e.stopped) for k, e in st.entities.items() if k in poses}
        fleet.feed_poses(now, poses, stopped)
        fleet.poll(now)
        execu.update(now, poses, stopped)

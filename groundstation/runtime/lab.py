"""The lab's side of the runtime: open every car's link and wait until each is heard.

Why: `tailbot run`, the `lab` calibration executor and `tailbot preflight` connect the same way,
and a car that is not heard must be diagnosed, not only reported: a signing mismatch (the car's
frames arrive but are dropped for their signature) reads differently from a dead radio.
"""

from __future__ import annotations

import gc
import sys
import time
from collections.abc import Iterator, Mapping
from typing import Any

from groundstation.errors import BadInput, LinkError
from groundstation.fleet.link import CarLink, check_url, read_key_file
from groundstation.fleet.loop import Fleet
from groundstation.scenario import Scenario


def freeze_heap(collect: bool = True) -> None:
    """Collect once (`collect`), then move every object alive now (modules, scenario, plan, OpenCV, the
    dialect) out of the cyclic collector's reach (`gc.freeze`). `tailbot run` calls it twice: with the
    full collection before any link opens (the pause then starves no heartbeat), and without it once
    the setup is done (freezing is a list splice, no pause), so no collection walks the setup's objects.

    Why: a full (generation 2) collection stops every thread while it walks every object; on a loaded
    machine one took over 1 s during a re-plan, and the heartbeat keeper, the tracking thread and the
    loop all stopped with it (GCS heartbeat gap 1.04 s; tracking "lost" 8 s; issue 30). Measured on
    the re-plan alone: gen-2 pause 0.44 s and a 10 ms sleeper woken 0.43 s late; frozen: 0.07 s. The
    collection itself, run after the setup with the links open, was the 0.83 s heartbeat gap before arming
    under load (80 k objects after the plan: 0.08 s quiet, so ~0.8 s at the 0.1x CPU share of that load)."""
    if collect:
        gc.collect()
    gc.freeze()


def signing_diagnosis(link: CarLink) -> str | None:
    """Why a car that sends frames is not heard, when its signing state differs from ours."""
    signing = getattr(getattr(link.conn, "mav", None), "signing", None)
    if link.signed and signing is not None:
        unsigned = getattr(signing, "reject_count", 0) - getattr(signing, "badsig_count", 0)
        if unsigned > 0:
            return (f"the car's frames arrive unsigned ({unsigned} dropped): it has no signing key; "
                    "provision the lab key with `tailbot keys provision` (or `tailbot flash`), or run with --no-sign")
        if getattr(signing, "badsig_count", 0):
            return (f"the car signs with another key ({signing.badsig_count} frames failed the check): provision "
                    "the lab key with `tailbot keys provision`, or give its key with --key-file")
    return None


def wait_for_cars(fleet: Fleet, urls: Mapping[str, str], clock: Any, timeout: float) -> None:
    """Poll the links until every car has been heard (its system id adopted), else LinkError."""
    deadline = time.monotonic() + timeout

    def heard(link: CarLink) -> bool:          # a car HEARTBEAT seen and its system id adopted
        return link.session.connected and not link.discover

    while not all(heard(link) for link in fleet.links.values()):
        if time.monotonic() > deadline:
            silent = [c for c, link in fleet.links.items() if not heard(link)]
            why = [f"{c}: {d}" for c in silent if (d := signing_diagnosis(fleet.links[c])) is not None]
            if why:
                raise LinkError("signing mismatch — " + "; ".join(why))
            raise LinkError(f"no heartbeat within {timeout:.0f} s from {', '.join(silent)} "
                            f"({', '.join(urls[c] for c in silent)}): check the radio, the URL and that the car "
                            "is powered")
        fleet.poll(clock())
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


def signing_key(key_file: str | None, no_sign: bool, who: str = "tailbot run") -> bytes | None:
    """Signing is on by default for lab runs: the given key file, else the default one if it exists."""
    from groundstation.fleet import link as link_mod

    if no_sign:
        return None
    if key_file:
        return read_key_file(key_file)
    path = link_mod.DEFAULT_KEY.expanduser()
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

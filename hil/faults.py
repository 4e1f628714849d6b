"""Fault injection for `tailbot sim`: a seeded FaultPlan (link loss, corruption, outages, camera
dropout, car reboots, wheel stalls) and the FaultInjector the lockstep loop applies it with.

Why a separate module: the faults come from two places (the scenario's `[hil.faults]` table and
the `tailbot sim` flags) and touch three parts of the rig (radio parameters, the orchestrator's
reboot, the physics' wheel command), so the parsing, validation and timing live in one place and
the sim loop only calls `injector.before_step(now)` / `injector.frame_ok(t)`.

Scenario form (every key optional):

    [hil.faults]
    link_loss = 0.2                 # probability an air packet is lost (both directions)
    link_corrupt = 0.01             # probability an air packet has a flipped bit
    link_duplicate = 0.05           # probability an air packet arrives twice
    link_outages = [[20.0, 5.0]]    # [start s, duration s]: nothing gets through
    camera_dropout = 0.1            # probability a camera frame is dropped, or [[start, duration], ...]
    reboots = ["r1@30"]             # power-cycle car r1 at t = 30 s
    stalls = ["r1@12:3"]            # wheels of r1 blocked from t = 12 s for 3 s (default 5 s)
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.errors import BadInput
from hil.radio import RadioParams

DEFAULT_STALL_S = 5.0
KNOWN_KEYS = ("link_loss", "link_corrupt", "link_duplicate", "link_outages", "camera_dropout", "reboots", "stalls")
Notify = Callable[[str], None]


@dataclass(frozen=True)
class Window:
    """A time interval [start, start + duration) in simulated seconds."""

    start: float
    duration: float

    def contains(self, t: float) -> bool:
        return self.start <= t < self.start + self.duration


@dataclass(frozen=True)
class CarFault:
    """A fault on one car at time `t` (a stall also lasts `duration` s)."""

    car: str
    t: float
    duration: float = 0.0
    origin: str = ""             # where it was given (file:line: key, or the flag), for error messages


@dataclass(frozen=True)
class FaultPlan:
    """Every fault of one run; all random choices come from `seed` (the run's --seed)."""

    link_loss: float = 0.0
    link_corrupt: float = 0.0
    link_duplicate: float = 0.0
    link_outages: tuple[Window, ...] = ()
    camera_dropout: float = 0.0
    camera_outages: tuple[Window, ...] = ()
    reboots: tuple[CarFault, ...] = ()
    stalls: tuple[CarFault, ...] = ()
    seed: int = 0

    @property
    def empty(self) -> bool:
        return not (self.link_loss or self.link_corrupt or self.link_duplicate or self.link_outages or self.camera_dropout
                    or self.camera_outages or self.reboots or self.stalls)

    def merged(self, other: FaultPlan) -> FaultPlan:
        """`other` (the command line) on top of self (the scenario): rates replace, lists add up."""
        return FaultPlan(
            link_loss=other.link_loss or self.link_loss,
            link_corrupt=other.link_corrupt or self.link_corrupt,
            link_duplicate=other.link_duplicate or self.link_duplicate,
            link_outages=self.link_outages + other.link_outages,
            camera_dropout=other.camera_dropout or self.camera_dropout,
            camera_outages=self.camera_outages + other.camera_outages,
            reboots=self.reboots + other.reboots,
            stalls=self.stalls + other.stalls,
            seed=other.seed or self.seed,
        )

    def check_cars(self, cars: Iterable[str]) -> FaultPlan:
        known = list(cars)
        for f in self.reboots + self.stalls:
            if f.car not in known:
                raise BadInput(f"{f.origin or 'fault'}: unknown car {f.car!r}; the scenario's cars are: "
                               f"{', '.join(known)}")
        return self

    def radio(self, base: RadioParams) -> RadioParams:
        """The radio parameters with this plan's loss, corruption and outages applied."""
        kw: dict[str, Any] = {}
        if self.link_loss:
            kw["loss"] = self.link_loss
        if self.link_corrupt:
            # a per-packet probability P becomes the bit error rate that flips >= 1 bit with probability P
            bits = 8 * min(base.packet_bytes, 32)       # a typical short MAVLink frame
            kw["bit_error_rate"] = 1.0 - (1.0 - self.link_corrupt) ** (1.0 / bits)
        if self.link_duplicate:
            kw["duplicate"] = self.link_duplicate
        if self.link_outages:
            kw["outages"] = tuple(base.outages) + tuple((w.start, w.duration) for w in self.link_outages)
        return replace(base, **kw).validate() if kw else base

    def describe(self) -> list[str]:
        """One line per fault, for the operator and the event log."""
        out = []
        if self.link_loss:
            out.append(f"radio packet loss {self.link_loss:.1%}")
        if self.link_corrupt:
            out.append(f"radio packet corruption {self.link_corrupt:.1%}")
        if self.link_duplicate:
            out.append(f"radio packet duplication {self.link_duplicate:.1%}")
        out += [f"radio outage at {w.start:g} s for {w.duration:g} s" for w in self.link_outages]
        if self.camera_dropout:
            out.append(f"camera frame dropout {self.camera_dropout:.1%}")
        out += [f"camera outage at {w.start:g} s for {w.duration:g} s" for w in self.camera_outages]
        out += [f"reboot of {f.car} at {f.t:g} s" for f in self.reboots]
        out += [f"wheel stall of {f.car} at {f.t:g} s for {f.duration:g} s" for f in self.stalls]
        return out


# --------------------------------------------------------------------------------------------- parsing


def _prob(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise BadInput(f"{what} must be a probability in 0..1 (e.g. 0.2), got {v!r}")
    v = float(v)
    if not (math.isfinite(v) and 0.0 <= v <= 1.0):
        raise BadInput(f"{what} = {v} must be a probability in 0..1 (e.g. 0.2)")
    return v


def _time(v: Any, what: str, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise BadInput(f"{what} must be a number of seconds, got {v!r}")
    v = float(v)
    if not math.isfinite(v) or v < 0 or (positive and v == 0):
        raise BadInput(f"{what} = {v} must be a finite number of seconds {'> 0' if positive else '>= 0'}")
    return v


def parse_window(text: str, what: str) -> Window:
    """"START:DURATION" (seconds) -> Window."""
    m = re.fullmatch(r"\s*([^:]+):([^:]+)\s*", str(text))
    if not m:
        raise BadInput(f"{what} {text!r} must be START:DURATION in seconds, e.g. 20:5")
    try:
        a, b = float(m.group(1)), float(m.group(2))
    except ValueError:
        raise BadInput(f"{what} {text!r} must be START:DURATION in seconds, e.g. 20:5") from None
    return Window(_time(a, f"{what} start"), _time(b, f"{what} duration", positive=True))


def parse_car_fault(text: str, what: str, with_duration: bool) -> CarFault:
    """"CAR@T" or (stalls) "CAR@T[:DURATION]" -> CarFault."""
    pat = r"\s*([A-Za-z0-9_\-]+)@([^:@]+)(?::([^:@]+))?\s*" if with_duration else r"\s*([A-Za-z0-9_\-]+)@([^:@]+)\s*"
    form = "CAR@T[:DURATION], e.g. r1@12:3" if with_duration else "CAR@T, e.g. r1@30"
    m = re.fullmatch(pat, str(text))
    if not m:
        raise BadInput(f"{what} {text!r} must be {form}")
    try:
        t = float(m.group(2))
        d = float(m.group(3)) if with_duration and m.group(3) is not None else DEFAULT_STALL_S
    except ValueError:
        raise BadInput(f"{what} {text!r} must be {form}") from None
    return CarFault(m.group(1), _time(t, f"{what} time"),
                    _time(d, f"{what} duration", positive=True) if with_duration else 0.0, origin=what)


def _windows(v: Any, what: str) -> tuple[Window, ...]:
    if not isinstance(v, (list, tuple)):
        raise BadInput(f"{what} must be a list of [start_s, duration_s] pairs, e.g. [[20.0, 5.0]]")
    out = []
    for w in v:
        if isinstance(w, str):
            out.append(parse_window(w, what))
            continue
        if not isinstance(w, (list, tuple)) or len(w) != 2:
            raise BadInput(f"{what} entry {w!r} must be [start_s, duration_s], e.g. [20.0, 5.0]")
        out.append(Window(_time(w[0], f"{what} start"), _time(w[1], f"{what} duration", positive=True)))
    return tuple(out)


def _car_faults(v: Any, what: str, with_duration: bool) -> tuple[CarFault, ...]:
    if not isinstance(v, (list, tuple)):
        raise BadInput(f"{what} must be a list of strings such as [\"r1@30\"]")
    out = []
    for e in v:
        if isinstance(e, str):
            out.append(parse_car_fault(e, what, with_duration))
        elif isinstance(e, dict) and set(e) <= {"car", "t", "duration"} and "car" in e and "t" in e:
            if not isinstance(e["car"], str):
                raise BadInput(f"{what} entry {e!r}: car must be a robot id string")
            d = _time(e.get("duration", DEFAULT_STALL_S), f"{what} duration", True) if with_duration else 0.0
            out.append(CarFault(e["car"], _time(e["t"], f"{what} t"), d, origin=what))
        else:
            raise BadInput(f"{what} entry {e!r} must be \"CAR@T\" or {{ car = \"r1\", t = 30 }}")
    return tuple(out)


def _line_of(source: Path | None, key: str) -> str:
    """":N" of `key` inside the [hil.faults] table of the scenario file (best effort, for messages)."""
    if source is None:
        return ""
    try:
        lines = Path(source).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return ""
    inside = False
    for i, line in enumerate(lines):
        s = line.strip()
        if s.startswith("["):
            inside = bool(re.match(r"^\[\s*hil\s*\.\s*faults\s*\]", s))
            if re.match(r"^\[\s*hil\s*\]", s):
                inside = True
            continue
        if inside and re.match(rf"^{re.escape(key)}\s*=|^faults\s*=.*\b{re.escape(key)}\b", s):
            return f":{i + 1}"
    return ""


def plan_from_table(table: Any, source: Path | None = None, seed: int = 0) -> FaultPlan:
    """The scenario's `[hil.faults]` table -> FaultPlan; every error names the file, line and key."""
    if table is None:
        return FaultPlan(seed=seed)
    where = str(source) if source is not None else "<scenario>"
    if not isinstance(table, dict):
        raise BadInput(f"{where}{_line_of(source, 'faults')}: hil.faults must be a table of fault = value")
    kw: dict[str, Any] = {"seed": seed}
    for key, v in table.items():
        pre = f"{where}{_line_of(source, key)}: hil.faults.{key}"
        try:
            if key == "link_loss":
                kw["link_loss"] = _prob(v, pre)
            elif key == "link_corrupt":
                kw["link_corrupt"] = _prob(v, pre)
            elif key == "link_duplicate":
                kw["link_duplicate"] = _prob(v, pre)
            elif key == "link_outages":
                kw["link_outages"] = _windows(v, pre)
            elif key == "camera_dropout":
                if isinstance(v, (list, tuple)):
                    kw["camera_outages"] = _windows(v, pre)
                else:
                    kw["camera_dropout"] = _prob(v, pre)
            elif key == "reboots":
                kw["reboots"] = _car_faults(v, pre, with_duration=False)
            elif key == "stalls":
                kw["stalls"] = _car_faults(v, pre, with_duration=True)
            else:
                raise BadInput(f"{pre}: unknown fault; known: {', '.join(KNOWN_KEYS)}")
        except BadInput as exc:
            msg = str(exc)
            raise BadInput(msg if msg.startswith(pre) else f"{pre}: {msg}") from None
    return FaultPlan(**kw)


def plan_from_args(link_loss: float | None = None, link_corrupt: float | None = None,
                   link_outage: Sequence[str] = (), camera_dropout: str | None = None,
                   reboot: Sequence[str] = (), stall: Sequence[str] = (), seed: int = 0,
                   link_duplicate: float | None = None) -> FaultPlan:
    """The `tailbot sim` fault flags -> FaultPlan (each error names the flag)."""
    cam_p, cam_w = 0.0, ()
    if camera_dropout is not None:
        if ":" in str(camera_dropout):
            cam_w = (parse_window(camera_dropout, "--camera-dropout"),)
        else:
            try:
                cam_p = _prob(float(camera_dropout), "--camera-dropout")
            except ValueError:
                raise BadInput(f"--camera-dropout {camera_dropout!r} must be a probability P or START:DURATION") from None
    return FaultPlan(
        link_loss=_prob(link_loss, "--link-loss") if link_loss is not None else 0.0,
        link_corrupt=_prob(link_corrupt, "--link-corrupt") if link_corrupt is not None else 0.0,
        link_duplicate=_prob(link_duplicate, "--link-duplicate") if link_duplicate is not None else 0.0,
        link_outages=tuple(parse_window(w, "--link-outage") for w in link_outage),
        camera_dropout=cam_p, camera_outages=cam_w,
        reboots=tuple(parse_car_fault(r, "--reboot", False) for r in reboot),
        stalls=tuple(parse_car_fault(s, "--stall", True) for s in stall),
        seed=seed,
    )


# --------------------------------------------------------------------------------------------- applying


class FaultInjector:
    """Applies a FaultPlan to a running Orchestrator: reboots and stalls on time, frames dropped,
    and one operator message (via `notify`) when each fault starts and ends."""

    def __init__(self, plan: FaultPlan, orch: Any, notify: Notify | None = None) -> None:
        self.plan = plan
        self.orch = orch
        self.notify = notify or (lambda msg: None)
        self.rng = np.random.default_rng([int(plan.seed) & 0xFFFFFFFF, 0xFA17])
        self._reboots = sorted(plan.reboots, key=lambda f: f.t)
        self._done_reboots = 0
        self._active: set[tuple[str, int]] = set()       # (kind, index) of faults in progress
        self.reboots_done: list[tuple[str, float]] = []
        self.frames_dropped = 0
        self.frames_seen = 0
        self._stall_cars: set[str] = set()
        self.outage_stops: list[dict[str, Any]] = []     # per outage and car: how fast the car stopped
        if plan.stalls:
            self._wrap_world()

    def _wrap_world(self) -> None:
        """Blocked wheels: while a car is stalled its wheel speed is forced to 0, whatever it commands."""
        world = self.orch.world
        original = world.set_command

        def set_command(robot_id: str, speed: float, steer: float, hook: int | bool = 0) -> None:
            if robot_id in self._stall_cars:
                original(robot_id, 0.0, steer, hook)
                world.cars[robot_id].v_motor = 0.0
                return
            original(robot_id, speed, steer, hook)

        world.set_command = set_command

    def before_step(self, now: float) -> None:
        """Call once per ground-station cycle, before advancing the rig."""
        p = self.plan
        while self._done_reboots < len(self._reboots) and now >= self._reboots[self._done_reboots].t:
            f = self._reboots[self._done_reboots]
            self._done_reboots += 1
            self.notify(f"FAULT at {now:.2f} s: rebooting car {f.car} (power cycle, injected)")
            self.orch.reboot(f.car)
            self.reboots_done.append((f.car, now))
        for i, w in enumerate(p.link_outages):
            if self._edge(("radio", i), w.contains(now), now,
                          f"radio outage for {w.duration:g} s (injected): nothing gets through",
                          "radio outage over: link back") == "on":
                for rid, car in self.orch.world.cars.items():
                    self.outage_stops.append({"car": rid, "outage_start": round(now, 3), "outage_s": w.duration,
                                              "speed_at_start": round(abs(car.v_motor), 4),
                                              "commanded_zero_after_s": None, "speed_at_zero": None,
                                              "stopped_after_s": None})
            self._watch_stop(now)
        for i, w in enumerate(p.camera_outages):
            self._edge(("camera", i), w.contains(now), now, f"camera outage for {w.duration:g} s (injected)",
                       "camera outage over: frames back")
        for i, f in enumerate(p.stalls):
            on = f.t <= now < f.t + f.duration
            self._edge(("stall", i), on, now, f"wheels of {f.car} blocked for {f.duration:g} s (injected)",
                       f"wheels of {f.car} free again")
            if on:
                self._stall_cars.add(f.car)
            elif not any(g.car == f.car and g.t <= now < g.t + g.duration for g in p.stalls):
                self._stall_cars.discard(f.car)
        if self._stall_cars:
            for car in self._stall_cars:           # take effect now, not only at the next firmware tick
                self.orch.world.cars[car].v_motor = 0.0

    def _watch_stop(self, now: float) -> None:
        """Measure, from the physics, when each car came to rest after an outage began (failsafe check)."""
        for rec in self.outage_stops:
            if now <= rec["outage_start"]:
                continue
            if rec["commanded_zero_after_s"] is None:
                cmd = getattr(self.orch, "actuators", {}).get(rec["car"], {}).get("speed", 0.0)
                if cmd == 0.0:
                    rec["commanded_zero_after_s"] = round(now - rec["outage_start"], 3)
                    rec["speed_at_zero"] = round(abs(self.orch.world.cars[rec["car"]].v_motor), 4)
            if rec["stopped_after_s"] is None and abs(self.orch.world.cars[rec["car"]].v_motor) < 0.02:
                rec["stopped_after_s"] = round(now - rec["outage_start"], 3)

    def _edge(self, key: tuple[str, int], on: bool, now: float, start_msg: str, end_msg: str) -> str | None:
        if on and key not in self._active:
            self._active.add(key)
            self.notify(f"FAULT at {now:.2f} s: {start_msg}")
            return "on"
        if not on and key in self._active:
            self._active.discard(key)
            self.notify(f"FAULT at {now:.2f} s: {end_msg}")
            return "off"
        return None

    def frame_ok(self, t: float) -> bool:
        """False when the camera frame captured at `t` is dropped (random dropout or a camera outage)."""
        self.frames_seen += 1
        p = self.plan
        drop = any(w.contains(t) for w in p.camera_outages)
        if not drop and p.camera_dropout > 0:
            drop = bool(self.rng.random() < p.camera_dropout)
        if drop:
            self.frames_dropped += 1
        return not drop

    def stats(self) -> dict[str, Any]:
        radio = {rid: r.stats for rid, r in getattr(self.orch, "radios", {}).items()}
        return {"faults": self.plan.describe(), "reboots": [list(r) for r in self.reboots_done],
                "frames_dropped": self.frames_dropped, "frames_seen": self.frames_seen, "radio": radio,
                "outage_stops": self.outage_stops}

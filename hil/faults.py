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
    car_link_outages = ["r2@40:3"]  # only r2's radio: nothing gets through from t = 40 s for 3 s
    gcs_heartbeat_drops = [[40.0, 2.0]]   # every GCS HEARTBEAT to every car dropped (the rest flows)

`tailbot sim serve --fault-stdin` also takes faults while it runs, one a line on stdin, starting at
the simulated time the line is read (`FaultInjector.command`): a test or an operator injects a fault
at a phase of the mission (e.g. mid-tow) however late that phase comes on a loaded machine:

    reboot CAR | stall CAR SECONDS | link-outage [CAR] SECONDS | camera-dropout SECONDS
    gcs-heartbeat-drop SECONDS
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
KNOWN_KEYS = ("link_loss", "link_corrupt", "link_duplicate", "link_outages", "camera_dropout", "reboots", "stalls",
              "car_link_outages", "gcs_heartbeat_drops")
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
    car_outages: tuple[CarFault, ...] = ()       # one car's radio out from t for duration
    heartbeat_drops: tuple[Window, ...] = ()     # GCS HEARTBEATs to every car dropped in these windows
    seed: int = 0

    @property
    def empty(self) -> bool:
        return not (self.link_loss or self.link_corrupt or self.link_duplicate or self.link_outages or self.camera_dropout
                    or self.camera_outages or self.reboots or self.stalls or self.car_outages
                    or self.heartbeat_drops)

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
            car_outages=self.car_outages + other.car_outages,
            heartbeat_drops=self.heartbeat_drops + other.heartbeat_drops,
            seed=other.seed or self.seed,
        )

    def check_cars(self, cars: Iterable[str]) -> FaultPlan:
        known = list(cars)
        for f in self.reboots + self.stalls + self.car_outages:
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
        out += [f"radio outage of {f.car} at {f.t:g} s for {f.duration:g} s" for f in self.car_outages]
        out += [f"GCS heartbeats dropped at {w.start:g} s for {w.duration:g} s" for w in self.heartbeat_drops]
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
            elif key == "car_link_outages":
                kw["car_outages"] = _car_faults(v, pre, with_duration=True)
            elif key == "gcs_heartbeat_drops":
                kw["heartbeat_drops"] = _windows(v, pre)
            else:
                raise BadInput(f"{pre}: unknown fault; known: {', '.join(KNOWN_KEYS)}")
        except BadInput as exc:
            msg = str(exc)
            raise BadInput(msg if msg.startswith(pre) else f"{pre}: {msg}") from None
    return FaultPlan(**kw)


def plan_from_args(link_loss: float | None = None, link_corrupt: float | None = None,
                   link_outage: Sequence[str] = (), camera_dropout: str | None = None,
                   reboot: Sequence[str] = (), stall: Sequence[str] = (), seed: int = 0,
                   link_duplicate: float | None = None, car_link_outage: Sequence[str] = (),
                   gcs_heartbeat_drop: Sequence[str] = ()) -> FaultPlan:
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
        car_outages=tuple(parse_car_fault(s, "--car-link-outage", True) for s in car_link_outage),
        heartbeat_drops=tuple(parse_window(w, "--gcs-heartbeat-drop") for w in gcs_heartbeat_drop),
        seed=seed,
    )


def plan_from_namespace(args: Any, seed: int) -> FaultPlan:
    """The fault flags of a parsed `tailbot sim` / `tailbot sim serve` command line -> FaultPlan."""
    g = lambda name: getattr(args, name, None)
    return plan_from_args(g("link_loss"), g("link_corrupt"), g("link_outage") or (), g("camera_dropout"),
                          g("reboot") or (), g("stall") or (), seed=seed, link_duplicate=g("link_duplicate"),
                          car_link_outage=g("car_link_outage") or (), gcs_heartbeat_drop=g("gcs_heartbeat_drop") or ())


COMMANDS = "reboot CAR | stall CAR SECONDS | link-outage [CAR] SECONDS | camera-dropout SECONDS | " \
           "gcs-heartbeat-drop SECONDS"


def parse_command(line: str, now: float) -> FaultPlan:
    """One fault command (`tailbot sim serve --fault-stdin`) -> the FaultPlan it adds, starting at `now`."""
    words = line.split()
    what = f"fault command {line.strip()!r}"
    if not words:
        raise BadInput(f"{what}: empty; commands: {COMMANDS}")
    kind, rest = words[0], words[1:]

    def seconds(text: str) -> float:
        try:
            return _time(float(text), f"{what}: SECONDS", positive=True)
        except ValueError:
            raise BadInput(f"{what}: {text!r} is not a number of seconds; commands: {COMMANDS}") from None

    if kind == "reboot" and len(rest) == 1:
        return FaultPlan(reboots=(CarFault(rest[0], now, origin=what),))
    if kind == "stall" and len(rest) == 2:
        return FaultPlan(stalls=(CarFault(rest[0], now, seconds(rest[1]), origin=what),))
    if kind == "link-outage" and len(rest) == 2:
        return FaultPlan(car_outages=(CarFault(rest[0], now, seconds(rest[1]), origin=what),))
    if kind == "link-outage" and len(rest) == 1:
        return FaultPlan(link_outages=(Window(now, seconds(rest[0])),))
    if kind == "camera-dropout" and len(rest) == 1:
        return FaultPlan(camera_outages=(Window(now, seconds(rest[0])),))
    if kind == "gcs-heartbeat-drop" and len(rest) == 1:
        return FaultPlan(heartbeat_drops=(Window(now, seconds(rest[0])),))
    raise BadInput(f"{what}: not a fault command; commands: {COMMANDS}")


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
        self._hb_drop: Any = None
        self._wrapped = False
        self._apply_links(plan)
        if plan.stalls:
            self._wrap_world()

    def _apply_links(self, plan: FaultPlan) -> None:
        """One car's outages go into its own radio; heartbeat drops into an uplink filter on every radio."""
        radios = getattr(self.orch, "radios", {})
        for f in plan.car_outages:
            radios[f.car].add_outage(f.t, f.duration)
        if plan.heartbeat_drops:
            if self._hb_drop is None:
                from hil.radio import HeartbeatDrop

                self._hb_drop = HeartbeatDrop()
                for r in radios.values():
                    r.uplink_filter = self._hb_drop
            for w in plan.heartbeat_drops:
                self._hb_drop.add(w.start, w.duration)

    def command(self, line: str, now: float) -> FaultPlan:
        """A fault given while the rig runs (`parse_command`), from `now` on; BadInput for a bad line."""
        add = parse_command(line, now).check_cars(self.orch.world.cars)
        self.plan = replace(self.plan.merged(add), seed=self.plan.seed)
        self._reboots = sorted(self._reboots[self._done_reboots:] + list(add.reboots), key=lambda f: f.t)
        self._done_reboots = 0
        self._apply_links(add)
        for w in add.link_outages:                  # (the run's own windows went into the radio parameters)
            for r in getattr(self.orch, "radios", {}).values():
                r.add_outage(w.start, w.duration)
        if add.stalls and not self._wrapped:
            self._wrap_world()
        self.notify(f"fault command at {now:.2f} s: {'; '.join(add.describe())}")
        return add

    def _wrap_world(self) -> None:
        """Blocked wheels: while a car is stalled its wheel speed is forced to 0, whatever it commands."""
        self._wrapped = True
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
        for i, f in enumerate(p.car_outages):
            self._edge(("car_radio", i), f.t <= now < f.t + f.duration, now,
                       f"radio of {f.car} out for {f.duration:g} s (injected)", f"radio of {f.car} back")
        for i, w in enumerate(p.heartbeat_drops):
            self._edge(("hb_drop", i), w.contains(now), now,
                       f"GCS heartbeats to every car dropped for {w.duration:g} s (injected)",
                       "GCS heartbeats pass again")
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
                "outage_stops": self.outage_stops,
                "heartbeats_dropped": self._hb_drop.dropped if self._hb_drop is not None else 0}

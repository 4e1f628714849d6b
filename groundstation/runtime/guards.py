"""The run's guards, written once for every entry point: tracking, links, time budget, operator.

Why: each guard ends the run the same way (every car stopped, the stop acknowledged where the link
allows, a reason that names the entity or link and the likely fix); before this module the lab loop
had none of the HIL's guards (ArduPilot's failsafes are likewise one table, not one per frontend).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class GuardConfig:
    """Limits in seconds of the runtime clock; 0 (or None for the budget) switches a guard off."""

    tracking_lost_after: float = 5.0   # a car or task object untracked this long: stop every car
    never_seen_after: float = 10.0     # ... or never tracked this long after the start
    link_lost_after: float = 30.0      # a car's link silent this long (the car's own failsafe stopped it)
    max_time: float | None = None      # the run's time budget
    budget_label: str = "time"         # "simulated-time" / "wall-clock", for the reason


class Guards:
    """`check(now, last_seen, sessions)` -> the stop reason the first time a guard trips, else None."""

    def __init__(self, entities: Sequence[str], config: GuardConfig | None = None, *, start: float = 0.0,
                 tagless: Sequence[str] = ()) -> None:
        self.entities = list(entities)
        self.cfg = config or GuardConfig()
        self.start = start
        self.tagless = set(tagless)
        self.tripped: str | None = None
        self.kind: str | None = None
        self._lost_since: dict[str, float] = {}

    def check(self, now: float, last_seen: Mapping[str, float], sessions: Mapping[str, Any]) -> str | None:
        if self.tripped is not None:
            return None
        why = (self._tracking(now, last_seen) or self._links(now, sessions) or self._budget(now))
        if why is not None:
            self.tripped = why[1]
            self.kind = why[0]
            return why[1]
        return None

    def _tracking(self, now: float, seen: Mapping[str, float]) -> tuple[str, str] | None:
        c = self.cfg
        for e in self.entities:
            t = seen.get(e)
            if t is not None and c.tracking_lost_after > 0 and now - t > c.tracking_lost_after:
                return "tracking_lost", (f"tracking of {e} lost for {now - t:.1f} s (> {c.tracking_lost_after:g} s): "
                                         f"every car stopped; check that {e}'s tag is in the camera's view")
            if t is None and c.never_seen_after > 0 and now - self.start > c.never_seen_after:
                hint = (f"{e} has no tag in the scenario: add tag = {{ id = N }} to it"
                        if e in self.tagless else
                        f"check that {e}'s tag is in view, the scenario's tag id and size are right and the "
                        "camera sees the floor markers")
                return "never_seen", (f"{e} was never tracked in the first {c.never_seen_after:g} s: every car "
                                      f"stopped; {hint}")
        return None

    def _links(self, now: float, sessions: Mapping[str, Any]) -> tuple[str, str] | None:
        c = self.cfg
        if c.link_lost_after <= 0:
            return None
        for car, s in sessions.items():
            if s.lost:
                since = self._lost_since.setdefault(car, now)
                if now - since > c.link_lost_after:
                    return "link_lost", (f"link to {car} lost for {now - since:.1f} s (> {c.link_lost_after:g} s): "
                                         "every car stopped; check the radio, its power and range")
            else:
                self._lost_since.pop(car, None)
        return None

    def _budget(self, now: float) -> tuple[str, str] | None:
        c = self.cfg
        if c.max_time is not None and now - self.start >= c.max_time:
            return "budget", (f"{c.budget_label} budget of {c.max_time:.0f} s used up: every car stopped "
                              "(raise --max-time for a longer task)")
        return None

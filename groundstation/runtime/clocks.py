"""Clocks of the runtime: the wall clock in the lab, the lockstep simulation in the HIL.

Why: the ground-station core never reads a clock itself (DESIGN.md); the runtime asks its clock
for the time and to move one cycle on, so the same loop runs paced by the wall clock with real cars
and as fast as the simulation allows in the HIL (`hil.backends.LockstepClock`).
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    label: str                                    # "sim" or "wall", for progress lines

    def now(self) -> float: ...

    def advance(self, dt: float) -> float:
        """Let `dt` seconds pass (sleep, or step the simulation); returns the new time."""
        ...


class WallClock:
    """Seconds since the run started on `time.monotonic`; `advance` sleeps to a fixed cadence."""

    label = "wall"

    def __init__(self) -> None:
        self.t0 = time.monotonic()
        self._next = 0.0

    def now(self) -> float:
        return time.monotonic() - self.t0

    def advance(self, dt: float) -> float:
        now = self.now()
        self._next = max(self._next + dt, now)       # fell behind (a slow cycle): no burst of cycles
        if self._next > now:
            time.sleep(self._next - now)
        return self.now()

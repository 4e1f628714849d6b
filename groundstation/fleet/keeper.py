"""The heartbeat keeper: a thread that keeps the GCS heartbeat going while the control loop is busy.

Why: the cars stop when no GCS heartbeat arrives for FS_GCS_TIMEOUT (1 s), and the lab loop is one
thread that also plans, compiles, replans and renders; on a quiet 2-core machine a dispatch's
compile held it for 1.0-1.3 s and both cars' failsafes stopped them (issue 30). The sessions keep
their own cadence (5 Hz while armed); the keeper only fills a gap: when a link's last heartbeat is
`max_gap` s old it sends one itself (0.25 s, checked every 25 ms: on a machine with 12 runnable
processes on 2 cores the thread was measured to wake up to 0.2 s late, so the gap stays <= 0.5 s) (through the link's `io_lock`, so frames and records never
interleave). Nothing else of the session runs here: reads, resends and pose feedback stay in the loop.
Only for the wall clock: on the HIL's lockstep clock time does not pass while the loop computes.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from typing import Any

from groundstation.errors import LinkError


class HeartbeatKeeper:
    """`start()` a daemon thread checking every `period` s; `stop()` ends it. `filled`: heartbeats it sent."""

    def __init__(self, links: Mapping[str, Any], clock: Callable[[], float], *, max_gap: float = 0.25,
                 period: float = 0.025) -> None:
        if not (0 < period < max_gap):
            raise ValueError(f"keeper period {period} must be > 0 and below max_gap {max_gap}")
        self.links = dict(links)
        self.clock = clock
        self.max_gap = max_gap
        self.period = period
        self.filled: dict[str, int] = {car: 0 for car in self.links}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> HeartbeatKeeper:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="tailbot-heartbeat", daemon=True)
            self._thread.start()
        return self

    def tick(self, now: float) -> None:
        """One check of every link (the thread calls it; tests may call it directly)."""
        for car, link in self.links.items():
            last = link.last_heartbeat
            if last is None or now - last < self.max_gap:
                continue                      # not started yet (the session sends the first), or in time
            try:
                link.send_heartbeat(now)
            except LinkError:
                continue                      # the loop reports a failed link; nothing to add here
            self.filled[car] += 1

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self.tick(self.clock())

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

"""The hand-over from the control loop to the web server: rate-limited, bounded, drop-oldest.

Why: the loop must never wait for a browser. `offer` is called from the loop each cycle; it builds
a snapshot only when one is due (≤ `hz`, wall clock) and puts it into a deque of fixed length that
drops its oldest entry; the server's thread takes from it on its own timer (no wake-up call from the
loop). The server sends each client only the newest snapshot (a client that is slow or stalled skips snapshots, never blocks).
Events (faults, replans, stops) go the same way, in a longer bounded deque, all of them kept in
order for the page's log unless a burst overflows it.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any


class Publisher:
    """Snapshots and events for the server's thread (thread-safe; the server polls `take`)."""

    def __init__(self, hz: float = 10.0, depth: int = 4, event_depth: int = 2000) -> None:
        self.period = 1.0 / hz if hz > 0 else 0.0
        self.states: deque[dict[str, Any]] = deque(maxlen=depth)
        self.events: deque[dict[str, Any]] = deque(maxlen=event_depth)
        self.history: deque[dict[str, Any]] = deque(maxlen=event_depth)   # for pages opened later
        self.seq = 0
        self.dropped = 0
        self._next = 0.0
        self._lock = threading.Lock()

    def due(self) -> bool:
        return time.monotonic() >= self._next

    def offer(self, build: Callable[[], dict[str, Any]], force: bool = False) -> bool:
        """Build and queue a snapshot when one is due (or `force`); True when one was queued."""
        now = time.monotonic()
        if not force and now < self._next:
            return False
        self._next = now + self.period
        state = build()
        with self._lock:
            self.seq += 1
            state["seq"] = self.seq
            if len(self.states) == self.states.maxlen:
                self.dropped += 1
            self.states.append(state)
        return True

    def event(self, rec: dict[str, Any]) -> None:
        with self._lock:
            self.events.append(rec)
            self.history.append(rec)

    def take(self) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
        """The newest snapshot (older ones are dropped) and every event queued since the last take."""
        with self._lock:
            state = self.states[-1] if self.states else None
            self.states.clear()
            evs = list(self.events)
            self.events.clear()
        return state, evs

    def backlog(self) -> list[dict[str, Any]]:
        with self._lock:
            return list(self.history)


class EventTap:
    """A recorder in front of the run's recorder: every event also goes to the publisher."""

    SKIP = frozenset({"poses", "script_status"})       # per-cycle records: the snapshot carries them

    def __init__(self, recorder: Any, publisher: Publisher) -> None:
        self.rec = recorder
        self.pub = publisher

    def packet(self, t: float, raw: bytes, link: int = 0) -> None:
        self.rec.packet(t, raw, link)

    def event(self, t: float, kind: str, **data: Any) -> None:
        self.rec.event(t, kind, **data)
        if kind not in self.SKIP:
            from groundstation.fleet.records import _jsonable

            self.pub.event({"t": round(t, 4), "kind": kind, **_jsonable(data)})

    def summary(self, doc: dict[str, Any]) -> None:
        self.rec.summary(doc)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.rec, name)

"""Pending operations with retries and back-off: the common shape of every request/ack exchange."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

PENDING = "pending"
DONE = "done"
FAILED = "failed"


@dataclass(frozen=True)
class Retry:
    """Timeout before the first resend, its growth factor, its cap, and how many sends in total."""

    timeout: float = 0.5
    backoff: float = 2.0
    max_timeout: float = 4.0
    attempts: int = 6

    def delay(self, retries: int) -> float:
        """Wait after the `retries`-th resend (0 = first send)."""
        return min(self.timeout * self.backoff**retries, self.max_timeout)


class Op:
    """Handle for one request (upload, command, parameter set): poll `.state` or `.done`."""

    def __init__(self, kind: str, key: Any = None) -> None:
        self.kind = kind
        self.key = key
        self.state = PENDING
        self.result: Any = None
        self.error: str | None = None
        self.sends = 0            # messages sent for this op, first send included
        self.retries = 0          # resends caused by timeouts
        self.started_at: float | None = None
        self.finished_at: float | None = None

    @property
    def done(self) -> bool:
        return self.state != PENDING

    @property
    def ok(self) -> bool:
        return self.state == DONE

    def succeed(self, now: float, result: Any = None) -> None:
        if self.state == PENDING:
            self.state, self.result, self.finished_at = DONE, result, now

    def fail(self, now: float, error: str) -> None:
        if self.state == PENDING:
            self.state, self.error, self.finished_at = FAILED, error, now

    def __repr__(self) -> str:
        extra = f" error={self.error!r}" if self.error else ""
        return f"<Op {self.kind} {self.key!r} {self.state} sends={self.sends}{extra}>"


class Timer:
    """Deadline for the next resend of one op; resets on progress, grows with each timeout."""

    def __init__(self, retry: Retry) -> None:
        self.retry = retry
        self.deadline = 0.0
        self.consecutive = 0

    def arm(self, now: float, progressed: bool = True) -> None:
        if progressed:
            self.consecutive = 0
        self.deadline = now + self.retry.delay(self.consecutive)

    def expired(self, now: float) -> bool:
        return now >= self.deadline

    def bump(self, now: float) -> bool:
        """Count one timeout and re-arm; False when the attempts are used up."""
        self.consecutive += 1
        if self.consecutive >= self.retry.attempts:
            return False
        self.deadline = now + self.retry.delay(self.consecutive)
        return True

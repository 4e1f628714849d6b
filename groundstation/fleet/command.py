"""COMMAND_LONG with COMMAND_ACK waits and retries, one command in flight, emergency stop first.

Retries bump `confirmation` (MAVLink's way to mark a resend). A start of a script is never retried
once the car reports that script running or finished (see session.py), so a lost ACK cannot start
it twice.
"""

from __future__ import annotations

from collections import deque
from typing import Any

from groundstation.fleet.ops import Op, Retry, Timer
from groundstation.fleet.wire import (
    COMMAND_RESULTS,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_TEMPORARILY_REJECTED,
    Outgoing,
)


class _Command:
    def __init__(self, command: int, params: tuple[float, ...], retry: Retry, key: Any) -> None:
        self.command = command
        self.params = params
        self.op = Op("command", key)
        self.timer = Timer(retry)
        self.confirmation = 0


class CommandSender:
    """Queue of COMMAND_LONGs to one car; `send()` returns an op finished by the matching ACK."""

    def __init__(self, target: tuple[int, int], retry: Retry | None = None) -> None:
        self.target = target
        self.retry = retry or Retry(timeout=0.4, backoff=2.0, max_timeout=2.0, attempts=6)
        self._queue: deque[_Command] = deque()
        self._active: _Command | None = None
        self._out: list[Outgoing] = []

    @property
    def busy(self) -> bool:
        """A command is in flight (the queue behind it is empty whenever none is)."""
        return self._active is not None

    def send(self, now: float, command: int, *params: float, urgent: bool = False, key: Any = None,
             retry: Retry | None = None) -> Op:
        if len(params) > 7:
            raise ValueError("COMMAND_LONG takes at most 7 parameters")
        c = _Command(command, tuple(float(p) for p in params) + (0.0,) * (7 - len(params)),
                     retry or self.retry, key if key is not None else command)
        c.op.started_at = now
        if urgent:
            if self._active is not None:      # an emergency stop does not wait behind anything
                self._queue.appendleft(self._active)
                self._active = None
            self._queue.appendleft(c)
        else:
            self._queue.append(c)
        self._advance(now)
        return c.op

    def receive(self, now: float, name: str, fields: dict[str, Any]) -> None:
        c = self._active
        if name != "COMMAND_ACK" or c is None or int(fields["command"]) != c.command:
            return
        result = int(fields["result"])
        if result == MAV_RESULT_ACCEPTED:
            c.op.succeed(now, result)
        elif result == MAV_RESULT_IN_PROGRESS:
            c.timer.arm(now)
            return
        elif result == MAV_RESULT_TEMPORARILY_REJECTED:
            c.timer.deadline = min(c.timer.deadline, now + c.timer.retry.delay(c.timer.consecutive))
            return
        else:
            c.op.fail(now, f"car answered {COMMAND_RESULTS.get(result, result)}")
        self._active = None
        self._advance(now)

    def resolve(self, now: float, key: Any, result: Any) -> None:
        """Finish the op with `key` from other evidence (e.g. status shows the script running)."""
        if self._active is not None and self._active.op.key == key:
            self._active.op.succeed(now, result)
            self._active = None
            self._advance(now)
        for c in list(self._queue):
            if c.op.key == key:
                c.op.succeed(now, result)
                self._queue.remove(c)

    def poll(self, now: float) -> list[Outgoing]:
        c = self._active
        if c is not None and c.timer.expired(now):
            if c.timer.bump(now):
                c.op.retries += 1
                c.confirmation = min(c.confirmation + 1, 255)
                self._emit(c)
            else:
                c.op.fail(now, f"no COMMAND_ACK for command {c.command} after {c.op.sends} sends")
                self._active = None
                self._advance(now)
        out, self._out = self._out, []
        return out

    def cancel_all(self, now: float, why: str) -> None:
        for c in ([self._active] if self._active else []) + list(self._queue):
            c.op.fail(now, why)
        self._active = None
        self._queue.clear()

    def _advance(self, now: float) -> None:
        if self._active is None and self._queue:
            self._active = self._queue.popleft()
            self._active.timer.arm(now)
            self._emit(self._active)

    def _emit(self, c: _Command) -> None:
        c.op.sends += 1
        p = c.params
        self._out.append(Outgoing("COMMAND_LONG", {
            "target_system": self.target[0], "target_component": self.target[1], "command": c.command,
            "confirmation": c.confirmation, "param1": p[0], "param2": p[1], "param3": p[2], "param4": p[3],
            "param5": p[4], "param6": p[5], "param7": p[6]}))

"""Arming every car of a run, once for every executive (single-object, multi-object, calibration).

Why: arming is where a car refuses to move — a latched emergency stop, no GCS heartbeat — and the
operator must be told which car and why in full (the car's STATUSTEXT is cut at 50 characters). A
latched emergency stop is cleared only by an explicit operator action (`force`, e.g.
`tailbot run --clear-estop`), never silently, as ArduPilot's force-arm is an operator's decision.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

ESTOP_HINT = ("its emergency stop is latched from an earlier stop; check that the car is safe to move, "
              "then rerun with --clear-estop (the operator's decision to clear it)")


class Arming:
    """Optional parameter sets, then arm every car; retries a refused arm until `timeout` s.

    `update(now)` returns True once every car is armed, False when it gave up (`error` says which
    car and why), None while pending.
    """

    def __init__(self, sessions: Mapping[str, Any], timeout: float, *, params: Mapping[str, float] | None = None,
                 force: bool = False) -> None:
        self.sessions = dict(sessions)
        self.timeout = timeout
        self.params = dict(params or {})
        self.force = force
        self.error: str | None = None
        self._t0: float | None = None
        self._param_ops: dict[str, list[Any]] = {}
        self._arm_ops: dict[str, Any] = {}

    def update(self, now: float) -> bool | None:
        if self.error is not None:
            return False
        if self._t0 is None:
            self._t0 = now
            for car, s in self.sessions.items():
                self._param_ops[car] = [s.set_param(now, k, v) for k, v in self.params.items()]
        for car, s in self.sessions.items():
            op = self._arm_ops.get(car)
            if op is not None and op.done and not op.ok and not self.force and getattr(s, "estop_latched", False):
                # retrying cannot help: only the operator can clear the latch (`force`)
                self.error = f"could not arm {car}: {self.why(car, op)}"
                return False
            if op is None or (op.done and not op.ok and now - self._t0 < self.timeout):
                self._arm_ops[car] = s.arm(now, force=self.force) if self.force else s.arm(now)
        pending = any(not op.done for ops in self._param_ops.values() for op in ops)
        if pending and now - self._t0 <= self.timeout:
            return None
        if all(op.done and op.ok for op in self._arm_ops.values()):
            return True
        if now - self._t0 > self.timeout:
            self.error = "could not arm " + "; ".join(
                f"{c}: {self.why(c, op)}" for c, op in self._arm_ops.items() if not (op.done and op.ok))
            return False
        return None

    def why(self, car: str, op: Any) -> str:
        """The whole reason a car did not arm, from its state rather than its truncated STATUSTEXT."""
        s = self.sessions[car]
        if getattr(s, "estop_latched", False):
            return f"car answered denied: {ESTOP_HINT}"
        if getattr(s, "peer_signed", False) and not getattr(s, "link_signed", True):
            return (f"{op.error or 'no answer'} — signing mismatch: the car signs its frames (it holds a signing key) "
                    "and drops this run's unsigned commands; run with the lab key (drop --no-sign, or --key-file)")
        return str(op.error or "no answer")

"""Parameter protocol, GCS side: read the whole table (retrying missing indices) and verified sets."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

from groundstation.fleet.ops import Op, Retry, Timer
from groundstation.fleet.wire import Outgoing

MAV_PARAM_TYPE_REAL32 = 9
INT_TYPES = {1, 2, 3, 4, 5, 6, 7, 8}   # UINT8 .. INT64: values travel as C-cast floats


@dataclass(frozen=True)
class Param:
    name: str
    value: float
    type: int
    index: int


def f32(x: float) -> float:
    """The value as it survives a float32 field."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def same_value(a: float, b: float, ptype: int) -> bool:
    if ptype in INT_TYPES:
        return round(a) == round(b)
    return f32(a) == f32(b) or math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-9)


class _SetRequest:
    def __init__(self, name: str, value: float, ptype: int, retry: Retry) -> None:
        self.name, self.value, self.ptype = name, value, ptype
        self.op = Op("param_set", name)
        self.timer = Timer(retry)
        self.mismatches = 0


class ParamSync:
    """Holds the car's parameter table; `fetch_all()` and `set()` return ops that finish in `poll`."""

    def __init__(self, target: tuple[int, int], retry: Retry | None = None, gap: float = 0.3) -> None:
        self.target = target
        self.retry = retry or Retry(timeout=1.0, attempts=5)
        self.gap = gap                       # quiet time before asking for missing indices
        self.params: dict[str, Param] = {}
        self.by_index: dict[int, Param] = {}
        self.count: int | None = None
        self._fetch: Op | None = None
        self._fetch_timer = Timer(self.retry)
        self._last_value_at = 0.0
        self._sets: dict[str, _SetRequest] = {}
        self._out: list[Outgoing] = []

    # --- requests -----------------------------------------------------------------------------
    def fetch_all(self, now: float) -> Op:
        """Read every parameter (PARAM_REQUEST_LIST, then PARAM_REQUEST_READ for any gaps)."""
        if self._fetch is not None and not self._fetch.done:
            return self._fetch
        self._fetch = Op("param_fetch")
        self._fetch.started_at = now
        self.by_index.clear()
        self.count = None
        self._send_list(now)
        return self._fetch

    def set(self, now: float, name: str, value: float, ptype: int | None = None) -> Op:
        """Set `name` and finish only when the car echoes the same value back in PARAM_VALUE."""
        if len(name.encode()) > 16:
            raise ValueError(f"parameter name {name!r} is longer than 16 characters")
        if not math.isfinite(value):
            raise ValueError(f"parameter value for {name} must be finite, got {value}")
        known = self.params.get(name)
        ptype = ptype if ptype is not None else (known.type if known else MAV_PARAM_TYPE_REAL32)
        req = _SetRequest(name, float(value), ptype, self.retry)
        req.op.started_at = now
        old = self._sets.get(name)
        if old is not None and not old.op.done:
            old.op.fail(now, "superseded by a newer set")
        self._sets[name] = req
        self._send_set(now, req)
        return req.op

    # --- core -----------------------------------------------------------------------------------
    def receive(self, now: float, name: str, fields: dict[str, Any]) -> Param | None:
        if name != "PARAM_VALUE":
            return None
        pid = fields["param_id"]
        pid = pid.decode(errors="replace") if isinstance(pid, bytes) else str(pid)
        pid = pid.rstrip("\x00")
        p = Param(pid, float(fields["param_value"]), int(fields["param_type"]), int(fields["param_index"]))
        self.params[pid] = p
        count = int(fields["param_count"])
        if 0 <= p.index < 0xFFFF:
            self.by_index[p.index] = p
        if count > 0:
            self.count = count
        self._last_value_at = now
        if self._fetch is not None and not self._fetch.done:
            self._fetch_timer.arm(now)
            self._check_fetch(now)
        req = self._sets.get(pid)
        if req is not None and not req.op.done:
            if same_value(p.value, req.value, req.ptype):
                req.op.succeed(now, p)
            else:
                # a different echo: either a stale value in flight or the car refused/clamped it;
                # resend once at once, and give up on the second differing echo
                req.mismatches += 1
                if req.mismatches >= 2:
                    req.op.fail(now, f"car kept {pid}={p.value:g} (asked for {req.value:g})")
                else:
                    req.op.retries += 1
                    self._send_set(now, req)
        return p

    def poll(self, now: float) -> list[Outgoing]:
        if self._fetch is not None and not self._fetch.done and self._fetch_timer.expired(now):
            if not self._fetch_timer.bump(now):
                missing = self.missing()
                self._fetch.fail(now, f"no answer for {len(missing) if self.count else 'any'} parameter(s)")
            elif self.count is None:
                self._send_list(now, first=False)
            else:
                self._request_missing(now)
        elif (self._fetch is not None and not self._fetch.done and self.count is not None
              and now - self._last_value_at >= self.gap and self.missing()
              and self._fetch_timer.deadline - now > self.gap):
            # the list stream went quiet with holes: ask for them now instead of waiting out the timer
            self._request_missing(now)
        for req in self._sets.values():
            if req.op.done or not req.timer.expired(now):
                continue
            if req.timer.bump(now):
                req.op.retries += 1
                self._send_set(now, req, first=False)
            else:
                got = self.params.get(req.name)
                why = f"car answers {req.name}={got.value:g}" if got else "no PARAM_VALUE echo"
                req.op.fail(now, f"set {req.name}={req.value:g} not confirmed ({why})")
        out, self._out = self._out, []
        return out

    def missing(self) -> list[int]:
        if self.count is None:
            return []
        return [i for i in range(self.count) if i not in self.by_index]

    # --- helpers ----------------------------------------------------------------------------------
    def _check_fetch(self, now: float) -> None:
        if self.count is not None and not self.missing() and self._fetch is not None:
            self._fetch.succeed(now, dict(self.params))

    def _send_list(self, now: float, first: bool = True) -> None:
        assert self._fetch is not None
        self._fetch.sends += 1
        self._fetch.retries += 0 if first else 1
        self._fetch_timer.arm(now, progressed=first)
        self._out.append(Outgoing("PARAM_REQUEST_LIST", {"target_system": self.target[0],
                                                         "target_component": self.target[1]}))

    def _request_missing(self, now: float) -> None:
        assert self._fetch is not None
        self._fetch.retries += 1
        for i in self.missing()[:20]:
            self._fetch.sends += 1
            self._out.append(Outgoing("PARAM_REQUEST_READ", {
                "target_system": self.target[0], "target_component": self.target[1],
                "param_id": b"", "param_index": i}))
        self._last_value_at = now

    def _send_set(self, now: float, req: _SetRequest, first: bool = True) -> None:
        req.op.sends += 1
        if first:
            req.timer.arm(now)
        self._out.append(Outgoing("PARAM_SET", {
            "target_system": self.target[0], "target_component": self.target[1],
            "param_id": req.name.encode(), "param_value": req.value, "param_type": req.ptype}))

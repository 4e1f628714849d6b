"""The per-cycle snapshot the page draws: tracked (and in the HIL, true) poses, chains, per-car state.

Why plain lists and numbers: the snapshot is built in the control loop's thread (a consistent
view of one cycle) and serialised later in the server's thread; nothing in it refers back to live
objects that the loop goes on mutating.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from protocol import messages as M

MODES = {M.TAILBOT_MODE_IDLE: "idle", M.TAILBOT_MODE_SCRIPT: "script", M.TAILBOT_MODE_HOLD: "hold",
         M.TAILBOT_MODE_FAILSAFE: "failsafe"}
STATES = {M.MAV_STATE_STANDBY: "standby", M.MAV_STATE_ACTIVE: "active", M.MAV_STATE_CRITICAL: "critical",
          M.MAV_STATE_EMERGENCY: "emergency", M.MAV_STATE_FLIGHT_TERMINATION: "e-stopped",
          M.MAV_STATE_BOOT: "boot"}

Truth = Callable[[], dict[str, Any]]


def _r(v: float) -> float:
    return round(float(v), 4)


class LinkRate:
    """Packets per second of one link from its received count, over the last second or so."""

    def __init__(self) -> None:
        self.t0: float | None = None
        self.n0 = 0
        self.rate = 0.0

    def update(self, now: float, received: int) -> float:
        if self.t0 is None:
            self.t0, self.n0 = now, received
        elif now - self.t0 >= 1.0:
            self.rate = (received - self.n0) / (now - self.t0)
            self.t0, self.n0 = now, received
        return self.rate


def car_state(car: str, link: Any, now: float, rate: LinkRate) -> dict[str, Any]:
    """What a lab wants to know of one car: armed, mode, script, link health, signing, failsafe."""
    s = link.session
    hb = s.health.heartbeat
    conn = getattr(link, "conn", None)
    lost_n, got_n = int(getattr(conn, "mav_loss", 0) or 0), int(getattr(conn, "mav_count", 0) or 0)
    prog = s.progress
    last = s.health.last_heard
    failsafe = "link lost" if s.health.lost else (
        MODES.get(hb.custom_mode) == "failsafe" and "failsafe" or STATES.get(hb.system_status) == "e-stopped"
        and "e-stopped" or "ok") if hb is not None else "no heartbeat"
    return {
        "armed": bool(hb.armed) if hb is not None else False,
        "mode": MODES.get(hb.custom_mode, str(hb.custom_mode)) if hb is not None else "-",
        "status": STATES.get(hb.system_status, str(hb.system_status)) if hb is not None else "-",
        "script": None if prog is None else {"id": prog.script_id, "state": prog.state_name,
                                             "segment": prog.segment, "segments": prog.n_segments,
                                             "progress": _r(prog.progress)},
        "link": {"pps": round(rate.update(now, s.received), 1),
                 "loss": round(lost_n / (lost_n + got_n), 4) if lost_n + got_n else 0.0,
                 "heartbeat_age": None if last is None else round(max(0.0, now - last), 2),
                 "connected": bool(s.health.connected)},
        "signed": bool(getattr(link, "signed", False)),
        "peer_signed": bool(s.peer_signed),
        "failsafe": failsafe,
    }


class StateBuilder:
    """Builds a snapshot of a `Runtime` (and, in the HIL, of physics truth via `truth()`)."""

    def __init__(self, truth: Truth | None = None) -> None:
        self.truth = truth
        self.rates: dict[str, LinkRate] = {}

    def build(self, runtime: Any, now: float) -> dict[str, Any]:
        k = runtime.known
        links = getattr(runtime.fleet, "links", {})
        doc: dict[str, Any] = {
            "t": round(now, 4),
            "poses": {e: [_r(v) for v in p] for e, p in k.poses.items()},
            "captured": {e: round(t, 4) for e, t in k.captured.items()},
            "cars": {c: car_state(c, link, now, self.rates.setdefault(c, LinkRate())) for c, link in links.items()},
            "executive": _exec_line(runtime, k),
            "ended": None if runtime.end is None else {"kind": runtime.end.kind, "reason": runtime.end.reason,
                                                        "acked": dict(runtime.end.acked)},
        }
        if self.truth is not None:
            doc["truth"] = self.truth()
        return doc


def _exec_line(runtime: Any, known: Any) -> str:
    try:
        return str(runtime.executive.progress_line(known.poses, None))
    except Exception:  # noqa: BLE001 - a view must never take the loop down
        return ""


def hil_truth(orch: Any) -> Truth:
    """Physics truth of the HIL: every entity's true pose and each car's chain links."""
    def read() -> dict[str, Any]:
        w = orch.world
        return {"poses": {e: [_r(v) for v in p] for e, p in w.poses().items()},
                "chains": {rid: [[_r(x), _r(y)] for x, y in w.chain(rid)] for rid in w.cars}}
    return read

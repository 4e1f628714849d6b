"""What the operator sees of a run: one stderr line per fault-related event, in words.

Why: every entry point (`tailbot sim`, `tailbot run`, `sim serve`) must tell the operator the same
things the same way; fault codes are turned into the dialect's own descriptions (tailbot.xml) so a
failure reads "segment timed out before its end condition", not "fault code 1".
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any, TextIO

from groundstation.fleet.words import fault_words

OPERATOR_EVENTS = {
    "link_lost": "link to {car} lost ({silent_s} s silent): the car's failsafe stops it",
    "link_restored": "link to {car} restored",
    "link_error": "link to {car} failed: {error}",
    "fault": "{car} reported {fault}",
    "script_failed": "{car} script {script_id} ({label}) failed: {reason}",
    "paused": "{car} script {script_id} paused: {reason}",
    "stop_all": "STOP ALL: {reason}",
    "emergency_stop": "emergency stop sent to {car}",
    "stop_acknowledged": "stop acknowledged by {acked}{unacked}",
    "primitive_interrupted": "{car} primitive {primitive} interrupted ({why}): re-synchronising, then retrying",
    "step_interrupted": "step {step} interrupted ({cars}): re-synchronising, then redoing it",
    "resynced": "re-synchronised {car}{cars} after {after_s} s: continuing",
    "signing_mismatch": "{car}: {reason}",
    "fence_recovery": "{car} breached the geofence at {pose} ({outside_m} m out): bringing it back inside",
    "fence_recovered": "{car} is back inside the geofence at {pose}",
    "fence_stop": "{car} breached the geofence: {reason}",
    "step_deadline": "step {step} passed its deadline: {jobs} cut off",
    "wait": "{car}{cars} waits for {what}, at most {within_s} s",
    "loop_stall": "control loop busy for {seconds} s ({state}): no reads, resends or pose feedback meanwhile",
}


class OperatorLog:
    """The run recorder plus the operator's stderr lines; `clock_label` is "sim" or "wall"."""

    def __init__(self, recorder: Any, clock_label: str = "sim", stream: TextIO | None = None) -> None:
        self.rec = recorder
        self.label = clock_label
        self.stream = stream

    def packet(self, t: float, raw: bytes, link: int = 0) -> None:
        self.rec.packet(t, raw, link)

    def summary(self, doc: dict[str, Any]) -> None:
        self.rec.summary(doc)

    def say(self, t: float, msg: str) -> None:
        print(f"[{t:7.1f} s {self.label}] {msg}", file=self.stream or sys.stderr, flush=True)

    def event(self, t: float, kind: str, **data: Any) -> None:
        self.rec.event(t, kind, **data)
        fmt = OPERATOR_EVENTS.get(kind)
        if fmt is None:
            return
        d = {"car": "", "cars": "", "unacked": "", **data}
        if kind == "fault":
            d["fault"] = fault_words(int(data.get("code", -1)), data.get("detail"))
        try:
            self.say(t, fmt.format(**d))
        except (KeyError, IndexError, ValueError):
            self.say(t, f"{kind}: {data}")

    def sink(self) -> Callable[..., None]:
        return self.event

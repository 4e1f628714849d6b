"""Mission upload, GCS side: MISSION_COUNT -> MISSION_REQUEST(_INT) -> MISSION_ITEM_INT ... -> MISSION_ACK.

One upload in flight at a time (the protocol has one transaction per car); later uploads queue.
Uploads are keyed by script id and never repeated by accident: asking again for an id that is
queued, in flight or accepted returns the same op (a different item list under a used id is an error).
"""

from __future__ import annotations

from collections import deque
from typing import Any

from groundstation.fleet.ops import Op, Retry, Timer
from groundstation.fleet.wire import MAV_MISSION_ACCEPTED, MAV_MISSION_TYPE_MISSION, MISSION_RESULTS, Outgoing

ITEM_FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3",
               "param4", "x", "y", "z")


class _Upload:
    def __init__(self, script_id: int, items: list[dict[str, Any]], retry: Retry) -> None:
        self.script_id = script_id
        self.items = items
        self.op = Op("upload", script_id)
        self.timer = Timer(retry)
        self.last: Outgoing | None = None
        self.highest_requested = -1
        self.all_sent = False          # the last item went out at least once


class MissionUploader:
    """Uploads item lists; `loaded` is the script id the car last accepted."""

    def __init__(self, target: tuple[int, int], retry: Retry | None = None) -> None:
        self.target = target
        self.retry = retry or Retry(timeout=0.5, backoff=2.0, max_timeout=4.0, attempts=6)
        self.uploads: dict[int, _Upload] = {}
        self._queue: deque[_Upload] = deque()
        self._active: _Upload | None = None
        self.loaded: int | None = None
        self._out: list[Outgoing] = []

    def upload(self, now: float, script_id: int, items: list[dict[str, Any]]) -> Op:
        """Queue an upload of `items` (MISSION_ITEM_INT field dicts, item 0 the header)."""
        if not items:
            raise ValueError("a script upload needs at least its header item")
        clean = [self._item(i, it) for i, it in enumerate(items)]
        old = self.uploads.get(script_id)
        if old is not None and old.op.state != "failed":
            if old.items != clean:
                raise ValueError(f"script id {script_id} was already used for a different script; "
                                 "allocate a new id for new content")
            return old.op
        up = _Upload(script_id, clean, self.retry)
        up.op.started_at = now
        self.uploads[script_id] = up
        self._queue.append(up)
        self._advance(now)
        return up.op

    def receive(self, now: float, name: str, fields: dict[str, Any]) -> None:
        up = self._active
        if up is None:
            return
        if int(fields.get("mission_type", 0)) != MAV_MISSION_TYPE_MISSION:
            return
        if name in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(fields["seq"])
            if not 0 <= seq < len(up.items):
                return
            progressed = seq > up.highest_requested
            up.highest_requested = max(up.highest_requested, seq)
            up.all_sent = up.all_sent or seq == len(up.items) - 1
            self._send(now, up, Outgoing("MISSION_ITEM_INT", dict(up.items[seq])), progressed)
        elif name == "MISSION_ACK":
            result = int(fields["type"])
            if result == MAV_MISSION_ACCEPTED:
                if up.highest_requested < len(up.items) - 1:
                    return   # a stale ACK from an earlier transaction
                self.loaded = up.script_id
                up.op.succeed(now, {"items": len(up.items)})
            else:
                up.op.fail(now, f"car rejected the script: {MISSION_RESULTS.get(result, result)}")
            self._active = None
            self._advance(now)

    def loaded_evidence(self, now: float, script_id: int) -> None:
        """The car reports `script_id` loaded (TAILBOT_SCRIPT_STATUS): proof of acceptance if its ACK was lost."""
        up = self._active
        if up is not None and up.script_id == script_id and up.all_sent:
            self.loaded = script_id
            up.op.succeed(now, {"items": len(up.items), "via": "status"})
            self._active = None
            self._advance(now)

    def poll(self, now: float) -> list[Outgoing]:
        up = self._active
        if up is not None and up.timer.expired(now):
            if up.timer.bump(now):
                up.op.retries += 1
                assert up.last is not None
                up.op.sends += 1
                if up.highest_requested == len(up.items) - 1 and up.timer.consecutive >= 2:
                    # every item went out but no ACK came: the car may have accepted and its ACK got
                    # lost (it ignores items after accepting), so start the transaction over
                    up.highest_requested = -1
                    up.last = Outgoing("MISSION_COUNT", {
                        "target_system": self.target[0], "target_component": self.target[1],
                        "count": len(up.items), "mission_type": MAV_MISSION_TYPE_MISSION})
                self._out.append(up.last)
            else:
                stage = "MISSION_COUNT" if up.highest_requested < 0 else f"item {up.highest_requested}"
                up.op.fail(now, f"upload timed out after {up.op.sends} sends (stuck at {stage})")
                self._active = None
                self._advance(now)
        out, self._out = self._out, []
        return out

    def busy(self) -> bool:
        return self._active is not None or bool(self._queue)

    # --- helpers ----------------------------------------------------------------------------------
    def _advance(self, now: float) -> None:
        if self._active is not None or not self._queue:
            return
        self._active = up = self._queue.popleft()
        self.loaded = None      # the car's previous script is replaced once it accepts a count
        self._send(now, up, Outgoing("MISSION_COUNT", {
            "target_system": self.target[0], "target_component": self.target[1],
            "count": len(up.items), "mission_type": MAV_MISSION_TYPE_MISSION}), True)

    def _send(self, now: float, up: _Upload, msg: Outgoing, progressed: bool) -> None:
        up.last = msg
        up.op.sends += 1
        up.timer.arm(now, progressed)
        self._out.append(msg)

    def _item(self, seq: int, item: dict[str, Any]) -> dict[str, Any]:
        d = {k: item[k] for k in ITEM_FIELDS if k in item}
        missing = [k for k in ("command", "param1", "param2", "param3", "param4", "x", "y", "z") if k not in d]
        if missing:
            raise ValueError(f"mission item {seq} lacks {', '.join(missing)}")
        d.setdefault("frame", 1)
        d.setdefault("current", 0)
        d.setdefault("autocontinue", 1)
        d["seq"] = seq
        d.update(target_system=self.target[0], target_component=self.target[1],
                 mission_type=MAV_MISSION_TYPE_MISSION)
        return d

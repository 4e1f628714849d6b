"""Link health of one car: when it was last heard, its heartbeat state, lost/restored transitions."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from groundstation.fleet.wire import MAV_MODE_FLAG_SAFETY_ARMED


@dataclass(frozen=True)
class Heartbeat:
    """The car's last HEARTBEAT, decoded."""

    type: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)


class Health:
    """Tracks `last_heard`; `lost` turns True after `lost_after` s of silence and back on any message."""

    def __init__(self, lost_after: float = 3.0) -> None:
        self.lost_after = lost_after
        self.last_heard: float | None = None
        self.heartbeat: Heartbeat | None = None
        self.heartbeats = 0
        self.lost = False
        self.ever_connected = False

    def heard(self, now: float, name: str, fields: dict[str, Any]) -> str | None:
        """Note a message from the car; returns "link_restored" when it ends a loss."""
        self.last_heard = now
        if name == "HEARTBEAT":
            self.heartbeats += 1
            self.heartbeat = Heartbeat(int(fields["type"]), int(fields["base_mode"]),
                                       int(fields["custom_mode"]), int(fields["system_status"]))
        self.ever_connected = True
        if self.lost:
            self.lost = False
            return "link_restored"
        return None

    def check(self, now: float) -> str | None:
        """Returns "link_lost" once when the silence passes `lost_after`."""
        if self.lost or self.last_heard is None:
            return None
        if now - self.last_heard > self.lost_after:
            self.lost = True
            return "link_lost"
        return None

    @property
    def connected(self) -> bool:
        return self.ever_connected and not self.lost

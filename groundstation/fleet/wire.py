"""What the sans-IO cores exchange with the I/O shell: outgoing message requests and the ids they use.

Numbers are the MAVLink common ones and the Tailbot dialect's (docs/interfaces.md §2, §3); they are
fixed by the dialect, so the cores do not need a generated module to run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

# MAVLink common
MAV_TYPE_GCS = 6
MAV_TYPE_GROUND_ROVER = 10
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_STATE_FLIGHT_TERMINATION = 8
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_FRAME_LOCAL_NED = 1
MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_ACCEPTED = 0
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_IN_PROGRESS = 5
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = 246
MAV_CMD_DO_FLIGHTTERMINATION = 185
ARM_FORCE_MAGIC = 21196

# Tailbot dialect
TAILBOT_CMD_SCRIPT_START = 31050
TAILBOT_CMD_SCRIPT_ABORT = 31051
SCRIPT_IDLE, SCRIPT_LOADED, SCRIPT_RUNNING, SCRIPT_DONE, SCRIPT_FAILED, SCRIPT_ABORTED = range(6)
SCRIPT_STATES = ("idle", "loaded", "running", "done", "failed", "aborted")
ENTITY_OWN, ENTITY_TARGET, ENTITY_PARTNER = 0, 1, 2
MAX_SCRIPT_ID = 1 << 24   # script ids travel in a float32 command parameter: keep them exact

MISSION_RESULTS = {
    0: "accepted", 1: "error", 2: "unsupported frame", 3: "unsupported command", 4: "no space",
    5: "invalid", 6: "invalid param1", 7: "invalid param2", 8: "invalid param3", 9: "invalid param4",
    10: "invalid x", 11: "invalid y", 12: "invalid z", 13: "invalid sequence", 14: "denied",
    15: "operation cancelled",
}
COMMAND_RESULTS = {
    0: "accepted", 1: "temporarily rejected", 2: "denied", 3: "unsupported", 4: "failed",
    5: "in progress", 6: "cancelled",
}


@dataclass(frozen=True)
class Outgoing:
    """One message the core wants sent: the MAVLink name (e.g. "MISSION_COUNT") and its fields."""

    name: str
    fields: dict[str, Any] = field(default_factory=dict)

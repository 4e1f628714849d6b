"""What the sans-IO cores exchange with the I/O shell: outgoing message requests and the ids they use.

Numbers are the MAVLink common ones and the Tailbot dialect's (docs/interfaces.md §2, §3), imported
from the generated protocol/messages.py: one source per fact.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

# Every number below comes from the generated dialect (protocol/messages.py, made from tailbot.xml
# and common.xml): no hand copies (tests/fleet/test_fleet_wire.py fails on one).
from protocol import messages as _M  # noqa: E402
from protocol.script import MAX_SCRIPT_ID as _MAX_ID  # noqa: E402

MAV_TYPE_GCS = _M.MAV_TYPE_GCS
MAV_TYPE_GROUND_ROVER = _M.MAV_TYPE_GROUND_ROVER
MAV_AUTOPILOT_INVALID = _M.MAV_AUTOPILOT_INVALID
MAV_STATE_ACTIVE = _M.MAV_STATE_ACTIVE
MAV_STATE_FLIGHT_TERMINATION = _M.MAV_STATE_FLIGHT_TERMINATION
MAV_MODE_FLAG_SAFETY_ARMED = _M.MAV_MODE_FLAG_SAFETY_ARMED
MAV_FRAME_LOCAL_NED = _M.MAV_FRAME_LOCAL_NED
MAV_MISSION_TYPE_MISSION = _M.MAV_MISSION_TYPE_MISSION
MAV_MISSION_ACCEPTED = _M.MAV_MISSION_ACCEPTED
MAV_RESULT_ACCEPTED = _M.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = _M.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_IN_PROGRESS = _M.MAV_RESULT_IN_PROGRESS
MAV_CMD_COMPONENT_ARM_DISARM = _M.MAV_CMD_COMPONENT_ARM_DISARM
MAV_CMD_DO_SET_MODE = _M.MAV_CMD_DO_SET_MODE
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = _M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
MAV_CMD_DO_FLIGHTTERMINATION = _M.MAV_CMD_DO_FLIGHTTERMINATION
ARM_FORCE_MAGIC = 21196   # ArduPilot's force-arm magic (param2 of COMPONENT_ARM_DISARM): not in the XML

# Tailbot dialect
TAILBOT_CMD_SCRIPT_START = _M.TAILBOT_CMD_SCRIPT_START
TAILBOT_CMD_SCRIPT_ABORT = _M.TAILBOT_CMD_SCRIPT_ABORT
SCRIPT_IDLE, SCRIPT_LOADED, SCRIPT_RUNNING = _M.TAILBOT_SCRIPT_IDLE, _M.TAILBOT_SCRIPT_LOADED, _M.TAILBOT_SCRIPT_RUNNING
SCRIPT_DONE, SCRIPT_FAILED, SCRIPT_ABORTED = _M.TAILBOT_SCRIPT_DONE, _M.TAILBOT_SCRIPT_FAILED, _M.TAILBOT_SCRIPT_ABORTED
SCRIPT_STATES = ("idle", "loaded", "running", "done", "failed", "aborted")      # by TAILBOT_SCRIPT_STATE value
ENTITY_OWN, ENTITY_TARGET, ENTITY_PARTNER = (_M.TAILBOT_ENTITY_SELF, _M.TAILBOT_ENTITY_OBJECT,
                                             _M.TAILBOT_ENTITY_PARTNER)
MAX_SCRIPT_ID = _MAX_ID + 1   # exclusive bound: ids 1..2**24-1 travel exactly in a float32 parameter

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


def gcs_heartbeat() -> Outgoing:
    """The ground station's HEARTBEAT (the cars' GCS failsafe counts these)."""
    return Outgoing("HEARTBEAT", {"type": MAV_TYPE_GCS, "autopilot": MAV_AUTOPILOT_INVALID, "base_mode": 0,
                                  "custom_mode": 0, "system_status": MAV_STATE_ACTIVE})

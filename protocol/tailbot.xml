<?xml version="1.0"?>
<!-- Tailbot MAVLink dialect: common.xml plus the messages, commands and enums of the Tailbot
     cars (docs/interfaces.md sections 2 and 3). Single source of truth for pymavlink bindings
     (protocol/dialect.py) and for the firmware tables (protocol/messages.py). -->
<mavlink>
  <include>common.xml</include>
  <dialect>53</dialect>
  <enums>
    <enum name="MAV_CMD">
      <entry value="31050" name="TAILBOT_CMD_SCRIPT_START" hasLocation="false" isDestination="false">
        <description>Start the loaded motion script.</description>
        <param index="1" label="Script id">Id of the loaded script (must match the uploaded header).</param>
      </entry>
      <entry value="31051" name="TAILBOT_CMD_SCRIPT_ABORT" hasLocation="false" isDestination="false">
        <description>Abort the running motion script and stop the motors.</description>
      </entry>
    </enum>
    <enum name="TAILBOT_SEG">
      <description>Motion-script item commands (MISSION_ITEM_INT.command). They reuse the MAV_CMD user range 31000-31009 (WAYPOINT_USER_*/SPATIAL_USER_*), which common.xml reserves for this purpose.</description>
      <entry value="31000" name="TAILBOT_SEG_LINE">
        <description>Straight line to the end point (x, y); param1 speed (negative reverses).</description>
      </entry>
      <entry value="31001" name="TAILBOT_SEG_ARC">
        <description>Arc about the centre (x, y); param4 sweep in rad, positive CCW.</description>
      </entry>
      <entry value="31002" name="TAILBOT_SEG_STRIKE">
        <description>Circle at steering lock; param4 sweep in rad, positive CCW.</description>
      </entry>
      <entry value="31003" name="TAILBOT_SEG_WIND">
        <description>Wind the tail about the centre (x, y) at radius z; param4 turns, positive CCW.</description>
      </entry>
      <entry value="31004" name="TAILBOT_SEG_UNWIND">
        <description>Unwind the tail about the centre (x, y) at radius z; param4 turns, positive CCW.</description>
      </entry>
      <entry value="31005" name="TAILBOT_SEG_DOCK">
        <description>Dock tails with the partner centred at (x, y), partner sysid z; param4 role (0 anchor holds, 1 follower).</description>
      </entry>
      <entry value="31006" name="TAILBOT_SEG_SPLIT">
        <description>Split a docked pair; param4 role (0 hold, 1 drive), z distance.</description>
      </entry>
      <entry value="31007" name="TAILBOT_SEG_PAIR">
        <description>Drive as a docked pair towards the target point (x, y); param4 leader sysid, z offset.</description>
      </entry>
      <entry value="31008" name="TAILBOT_SEG_HOLD">
        <description>Hold still until the end condition.</description>
      </entry>
      <entry value="31009" name="TAILBOT_SEG_HOOK">
        <description>Arm (param1 1) or disarm (param1 0) the tail hook.</description>
      </entry>
      <entry value="31020" name="TAILBOT_SEG_HEADER">
        <description>Script header (item 0): param1 script id, param2 segment count, param3 target object tag id (-1 none), param4 role (TAILBOT_ROLE).</description>
      </entry>
    </enum>
    <enum name="TAILBOT_END">
      <description>Segment end conditions (param2 of a segment item).</description>
      <entry value="0" name="TAILBOT_END_DISTANCE"><description>Geometry complete.</description></entry>
      <entry value="1" name="TAILBOT_END_OBJECT_STOPPED"><description>Target object stopped (param4 = minimum segment distance before the check).</description></entry>
      <entry value="2" name="TAILBOT_END_DOCKED"><description>Tails docked.</description></entry>
      <entry value="3" name="TAILBOT_END_UNDOCKED"><description>Tails undocked.</description></entry>
      <entry value="4" name="TAILBOT_END_HOOKED"><description>Tail hooked.</description></entry>
      <entry value="5" name="TAILBOT_END_UNHOOKED"><description>Tail unhooked.</description></entry>
      <entry value="6" name="TAILBOT_END_TIME"><description>Segment lasts timeout seconds.</description></entry>
    </enum>
    <enum name="TAILBOT_ROLE">
      <description>Role of a car in a script header.</description>
      <entry value="0" name="TAILBOT_ROLE_SOLO"><description>Single car.</description></entry>
      <entry value="1" name="TAILBOT_ROLE_ANCHOR"><description>Anchor of a pair.</description></entry>
      <entry value="2" name="TAILBOT_ROLE_FOLLOWER"><description>Follower of a pair.</description></entry>
      <entry value="3" name="TAILBOT_ROLE_LEADER"><description>Leader of a pair.</description></entry>
    </enum>
    <enum name="TAILBOT_ENTITY">
      <description>Which entity a TAILBOT_POSE describes.</description>
      <entry value="0" name="TAILBOT_ENTITY_SELF"><description>The receiving car.</description></entry>
      <entry value="1" name="TAILBOT_ENTITY_OBJECT"><description>The target object.</description></entry>
      <entry value="2" name="TAILBOT_ENTITY_PARTNER"><description>The partner car.</description></entry>
    </enum>
    <enum name="TAILBOT_POSE_FLAGS" bitmask="true">
      <description>TAILBOT_POSE flags.</description>
      <entry value="1" name="TAILBOT_POSE_VALID"><description>Pose is valid.</description></entry>
      <entry value="2" name="TAILBOT_POSE_STOPPED"><description>Entity is stopped.</description></entry>
    </enum>
    <enum name="TAILBOT_SCRIPT_STATE">
      <description>Executor state in TAILBOT_SCRIPT_STATUS.</description>
      <entry value="0" name="TAILBOT_SCRIPT_IDLE"><description>No script.</description></entry>
      <entry value="1" name="TAILBOT_SCRIPT_LOADED"><description>Script uploaded, not started.</description></entry>
      <entry value="2" name="TAILBOT_SCRIPT_RUNNING"><description>Script running.</description></entry>
      <entry value="3" name="TAILBOT_SCRIPT_DONE"><description>Script completed.</description></entry>
      <entry value="4" name="TAILBOT_SCRIPT_FAILED"><description>Script failed (see reason).</description></entry>
      <entry value="5" name="TAILBOT_SCRIPT_ABORTED"><description>Script aborted by command.</description></entry>
    </enum>
    <enum name="TAILBOT_HALL">
      <description>Tail-end Hall sensor state.</description>
      <entry value="0" name="TAILBOT_HALL_FREE"><description>Nothing attached.</description></entry>
      <entry value="1" name="TAILBOT_HALL_HOOKED"><description>Tail hooked to itself.</description></entry>
      <entry value="2" name="TAILBOT_HALL_DOCKED"><description>Tail docked with a partner.</description></entry>
    </enum>
    <enum name="TAILBOT_MODE">
      <description>HEARTBEAT custom_mode of a car.</description>
      <entry value="0" name="TAILBOT_MODE_IDLE"><description>Idle.</description></entry>
      <entry value="1" name="TAILBOT_MODE_SCRIPT"><description>Running a script.</description></entry>
      <entry value="2" name="TAILBOT_MODE_HOLD"><description>Holding.</description></entry>
      <entry value="3" name="TAILBOT_MODE_FAILSAFE"><description>Failsafe (motors stopped).</description></entry>
    </enum>
    <enum name="TAILBOT_FAULT_CODE">
      <description>Fault codes (TAILBOT_FAULT.code, TAILBOT_SCRIPT_STATUS.reason).</description>
      <entry value="0" name="TAILBOT_FAULT_NONE"><description>No fault.</description></entry>
      <entry value="1" name="TAILBOT_FAULT_TIMEOUT"><description>Segment timed out before its end condition.</description></entry>
      <entry value="2" name="TAILBOT_FAULT_LINK_LOST"><description>No ground-station heartbeat within the failsafe timeout.</description></entry>
      <entry value="3" name="TAILBOT_FAULT_POSE_LOST"><description>No pose feedback within the failsafe timeout.</description></entry>
      <entry value="4" name="TAILBOT_FAULT_ESTOP"><description>Emergency stop (MAV_CMD_DO_FLIGHTTERMINATION).</description></entry>
      <entry value="5" name="TAILBOT_FAULT_BAD_SCRIPT"><description>Script rejected by validation.</description></entry>
      <entry value="6" name="TAILBOT_FAULT_NOT_ARMED"><description>Start requested while disarmed.</description></entry>
      <entry value="7" name="TAILBOT_FAULT_ESC"><description>ESC error or no ESC telemetry.</description></entry>
      <entry value="8" name="TAILBOT_FAULT_LOW_BATTERY"><description>Battery below the limit.</description></entry>
      <entry value="9" name="TAILBOT_FAULT_REPLAY"><description>Script id already executed (exactly-once guard).</description></entry>
      <entry value="10" name="TAILBOT_FAULT_REBOOT"><description>Script interrupted by a reboot.</description></entry>
      <entry value="11" name="TAILBOT_FAULT_INTERNAL"><description>Internal error (detail holds a code).</description></entry>
      <entry value="12" name="TAILBOT_FAULT_FENCE"><description>Geofence breach: the car left the FENCE_X x FENCE_Y box while running (detail: segment).</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="53000" name="TAILBOT_POSE">
      <description>Tracked pose of an entity in the arena frame (ground station to car, at least 10 Hz).</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp of the camera frame.</field>
      <field type="float" name="x" units="m">X position in the arena frame.</field>
      <field type="float" name="y" units="m">Y position in the arena frame.</field>
      <field type="float" name="theta" units="rad">Heading, CCW from the x axis.</field>
      <field type="float" name="vx" units="m/s">X velocity.</field>
      <field type="float" name="vy" units="m/s">Y velocity.</field>
      <field type="float" name="omega" units="rad/s">Yaw rate.</field>
      <field type="uint8_t" name="entity" enum="TAILBOT_ENTITY">Entity described.</field>
      <field type="uint8_t" name="flags" enum="TAILBOT_POSE_FLAGS" display="bitmask">Flags.</field>
    </message>
    <message id="53001" name="TAILBOT_SCRIPT_STATUS">
      <description>Motion-script executor status.</description>
      <field type="uint32_t" name="script_id">Script id.</field>
      <field type="float" name="progress">Progress within the segment, 0..1.</field>
      <field type="float" name="distance" units="m">Distance travelled in the segment.</field>
      <field type="uint8_t" name="segment">Current segment (1-based item index, 0 before start).</field>
      <field type="uint8_t" name="n_segments">Number of segments.</field>
      <field type="uint8_t" name="state" enum="TAILBOT_SCRIPT_STATE">Executor state.</field>
      <field type="uint8_t" name="reason" enum="TAILBOT_FAULT_CODE">Fault code when failed.</field>
    </message>
    <message id="53002" name="TAILBOT_DOCK_STATUS">
      <description>Tail docking state.</description>
      <field type="uint8_t" name="hall" enum="TAILBOT_HALL">Hall sensor state.</field>
      <field type="uint8_t" name="role">Docking role.</field>
      <field type="uint8_t" name="partner">Partner sysid (0 none).</field>
    </message>
    <message id="53003" name="TAILBOT_FAULT">
      <description>A fault occurred.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time since boot.</field>
      <field type="uint8_t" name="code" enum="TAILBOT_FAULT_CODE">Fault code.</field>
      <field type="int32_t" name="detail">Code-specific detail.</field>
    </message>
    <message id="53004" name="TAILBOT_EXEC_LOG">
      <description>Exactly-once execution record of a script id.</description>
      <field type="uint32_t" name="script_id">Script id.</field>
      <field type="uint32_t" name="boot_count">Boot counter.</field>
      <field type="uint16_t" name="runs">Times this id started since flash (must be at most 1).</field>
    </message>
  </messages>
</mavlink>

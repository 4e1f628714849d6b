"""One car's session, sans-IO: feed it decoded messages with `receive`, call `poll(now)` for what to send.

It keeps the car's link health, parameters, loaded script and progress, sends the GCS heartbeat
(1 Hz) and pose feedback (TAILBOT_POSE, fixed rate), and runs uploads and commands with retries.
It never blocks and never reads a clock: `now` (seconds, any origin) comes from the caller, so the
HIL orchestrator can drive it on simulated time and the lab loop on the wall clock.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from groundstation.fleet.command import CommandSender
from groundstation.fleet.health import Health
from groundstation.fleet.mission_upload import MissionUploader
from groundstation.fleet.ops import Op, Retry
from groundstation.fleet.paramsync import ParamSync
from groundstation.fleet.wire import (
    ARM_FORCE_MAGIC,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_FLIGHTTERMINATION,
    MAV_CMD_DO_SET_MODE,
    MAV_STATE_FLIGHT_TERMINATION,
    MAV_TYPE_GCS,
    MAX_SCRIPT_ID,
    SCRIPT_ABORTED,
    SCRIPT_DONE,
    SCRIPT_FAILED,
    SCRIPT_LOADED,
    SCRIPT_RUNNING,
    SCRIPT_STATES,
    TAILBOT_CMD_SCRIPT_ABORT,
    TAILBOT_CMD_SCRIPT_START,
    Outgoing,
    gcs_heartbeat,
)


@dataclass(frozen=True)
class SessionConfig:
    """Rates and timeouts of a session; the defaults suit a 57600-baud radio or a local socket."""

    heartbeat_hz: float = 1.0
    pose_hz: float = 10.0
    lost_after: float = 3.0
    pose_max_age: float = 0.5        # stale poses are not forwarded (the car's own timeout takes over)
    mission_retry: Retry = Retry(timeout=0.5, backoff=2.0, max_timeout=4.0, attempts=6)
    command_retry: Retry = Retry(timeout=0.4, backoff=2.0, max_timeout=2.0, attempts=6)
    param_retry: Retry = Retry(timeout=1.0, backoff=2.0, max_timeout=4.0, attempts=5)


@dataclass(frozen=True)
class ScriptProgress:
    """The car's last TAILBOT_SCRIPT_STATUS."""

    script_id: int
    state: int
    segment: int
    n_segments: int
    progress: float
    distance: float
    reason: int
    at: float

    @property
    def state_name(self) -> str:
        return SCRIPT_STATES[self.state] if 0 <= self.state < len(SCRIPT_STATES) else str(self.state)

    @property
    def finished(self) -> bool:
        return self.state in (SCRIPT_DONE, SCRIPT_FAILED, SCRIPT_ABORTED)


_HEAP = re.compile(r"heap (\d+) peak (\d+) free (\d+)")


def parse_heap(text: str) -> dict[str, int] | None:
    """The firmware's "heap LIVE peak PEAK free FREE" STATUSTEXT (bytes) as a dict, else None."""
    m = _HEAP.fullmatch(text.strip("\x00 "))
    return {"live": int(m.group(1)), "peak": int(m.group(2)), "free": int(m.group(3))} if m else None


@dataclass(frozen=True)
class PoseFeed:
    """One tracked pose to forward to the car (entity 0 own, 1 target object, 2 partner car)."""

    x: float
    y: float
    theta: float
    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0
    stopped: bool = False
    at: float = 0.0


@dataclass(frozen=True)
class Event:
    """Something the monitor and the event log want to know about."""

    t: float
    car: str
    kind: str
    data: dict[str, Any]


class CarSession:
    """State and protocol logic for one car (sysid/compid `target`), seen from the GCS."""

    def __init__(self, car: str, target: tuple[int, int] = (1, 1), config: SessionConfig | None = None) -> None:
        self.car = car
        self.target = target
        self._arm_requested = False          # heartbeats go fast from the arm request on
        self.config = cfg = config or SessionConfig()
        self.health = Health(cfg.lost_after)
        self.params = ParamSync(target, cfg.param_retry)
        self.mission = MissionUploader(target, cfg.mission_retry)
        self.commands = CommandSender(target, cfg.command_retry)
        self.progress: ScriptProgress | None = None
        self.dock: dict[str, int] | None = None
        self.heap: dict[str, int] | None = None     # the firmware's last heap report (live, peak, free; bytes)
        self.faults: list[dict[str, Any]] = []
        self.exec_log: dict[int, int] = {}                  # script id -> runs, as the car reports it
        self.poses: dict[int, PoseFeed] = {}
        self._starts: dict[int, Op] = {}
        self._events: list[Event] = []
        self._next_hb = 0.0
        self._pose_sent: dict[int, float] = {}     # entity -> capture time of the last pose sent
        self.received = 0
        self.link_signed = False         # we sign our frames (set by the link)
        self.peer_signed = False         # the car's frames arrive signed (it holds a key)

    # --- inbound --------------------------------------------------------------------------------
    def receive(self, now: float, name: str, sysid: int, compid: int, fields: dict[str, Any]) -> None:
        """Handle one decoded message; messages from other systems are ignored."""
        if sysid != self.target[0]:
            return
        if name == "HEARTBEAT" and int(fields.get("type", -1)) == MAV_TYPE_GCS:
            return
        self.received += 1
        ev = self.health.heard(now, name, fields)
        if ev:
            self._emit(now, ev, {})
        self.params.receive(now, name, fields)
        self.mission.receive(now, name, fields)
        self.commands.receive(now, name, fields)
        if name == "TAILBOT_SCRIPT_STATUS":
            self._on_status(now, fields)
        elif name == "TAILBOT_FAULT":
            f = {"code": int(fields["code"]), "detail": int(fields["detail"]),
                 "time_boot_ms": int(fields["time_boot_ms"])}
            self.faults.append(f)
            self._emit(now, "fault", f)
        elif name == "TAILBOT_DOCK_STATUS":
            self.dock = {k: int(fields[k]) for k in ("hall", "role", "partner")}
        elif name == "TAILBOT_EXEC_LOG":
            self.exec_log[int(fields["script_id"])] = int(fields["runs"])
        elif name == "STATUSTEXT":
            text = fields.get("text", "")
            text = text.decode(errors="replace") if isinstance(text, bytes) else text
            heap = parse_heap(text)
            if heap is not None:                # the firmware's heap report (firmware/link.py `heap`)
                self.heap = heap
                self._emit(now, "heap", heap)
            else:
                self._emit(now, "statustext", {"severity": int(fields.get("severity", 6)), "text": text})

    def _on_status(self, now: float, f: dict[str, Any]) -> None:
        p = ScriptProgress(int(f["script_id"]), int(f["state"]), int(f["segment"]), int(f["n_segments"]),
                           float(f["progress"]), float(f["distance"]), int(f["reason"]), now)
        prev, self.progress = self.progress, p
        if prev is None or (prev.script_id, prev.state, prev.segment) != (p.script_id, p.state, p.segment):
            self._emit(now, "script_status", {"script_id": p.script_id, "state": p.state_name,
                                              "segment": p.segment, "n_segments": p.n_segments,
                                              "reason": p.reason})
        if p.state == SCRIPT_LOADED:
            self.mission.loaded_evidence(now, p.script_id)
        if p.state >= SCRIPT_RUNNING:
            # the car is running (or ran) this script: a start whose ACK got lost is done, not resent
            self.commands.resolve(now, ("start", p.script_id), "status")

    # --- outbound -------------------------------------------------------------------------------
    def poll(self, now: float) -> list[Outgoing]:
        """Everything due at `now`: heartbeat, poses, resends; also checks link health."""
        out: list[Outgoing] = []
        if now >= self._next_hb:
            self._next_hb = _next_due(self._next_hb, self.heartbeat_period(), now)
            out.append(gcs_heartbeat())
        ev = self.health.check(now)
        if ev:
            self._emit(now, ev, {"silent_s": round(now - (self.health.last_heard or now), 3)})
        # each pose goes out once, in the first poll after it was captured (at most pose_hz per entity,
        # spaced by capture time): its age on arrival is then the same every time, which is what
        # the car's POSE_LAG compensation assumes (a 10 Hz timer beside a 10 Hz camera made it 0-100 ms)
        spacing = 0.9 / self.config.pose_hz
        for entity in sorted(self.poses):
            p = self.poses[entity]
            last = self._pose_sent.get(entity)
            if now - p.at > self.config.pose_max_age or (last is not None and 0.0 <= p.at - last < spacing):
                continue                        # stale, already sent, or too soon (a clock reset resends)
            self._pose_sent[entity] = p.at
            out.append(Outgoing("TAILBOT_POSE", {
                "time_usec": max(0, int(p.at * 1e6)), "x": p.x, "y": p.y, "theta": p.theta,
                "vx": p.vx, "vy": p.vy, "omega": p.omega, "entity": entity,
                "flags": 1 | (2 if p.stopped else 0)}))
        out += self.params.poll(now)
        out += self.mission.poll(now)
        out += self.commands.poll(now)
        return out

    def heartbeat_period(self) -> float:
        """1/heartbeat_hz, but at least five heartbeats per car failsafe window (FS_GCS_TIMEOUT when
        known; otherwise a 1 s window while the car is armed or a script may run), so a few lost frames
        cannot trip it."""
        period = 1.0 / self.config.heartbeat_hz
        fs = self.params.params.get("FS_GCS_TIMEOUT")
        if fs is not None and fs.value > 0:
            return min(period, fs.value / 5.0)
        hb = self.health.heartbeat
        starting = any(not op.done for op in self._starts.values())
        if starting or self._arm_requested or (hb is not None and hb.armed) or (self.progress is not None
                                                          and self.progress.state == SCRIPT_RUNNING):
            return min(period, 1.0 / 5.0)        # the car's failsafe applies while armed or running
        return period

    def set_pose(self, entity: int, pose: PoseFeed) -> None:
        """Latest tracked pose of `entity` (0 own, 1 target object, 2 partner) to forward."""
        self.poses[entity] = pose

    def clear_pose(self, entity: int) -> None:
        self.poses.pop(entity, None)

    # --- operations -----------------------------------------------------------------------------
    def fetch_params(self, now: float) -> Op:
        return self.params.fetch_all(now)

    def set_param(self, now: float, name: str, value: float, ptype: int | None = None) -> Op:
        return self.params.set(now, name, value, ptype)

    def upload(self, now: float, script_id: int, items: list[dict[str, Any]]) -> Op:
        """Upload a script's mission items; the same id again returns the same op (no resend)."""
        _check_script_id(script_id)
        return self.mission.upload(now, script_id, items)

    def start(self, now: float, script_id: int) -> Op:
        """Start an uploaded script, at most once per id for the life of the session.

        A new start of the same id is sent only after the car definitely refused the last one
        (COMMAND_ACK denied/failed, e.g. not armed); a start that timed out is never repeated.
        """
        _check_script_id(script_id)
        old = self._starts.get(script_id)
        if old is not None and not (old.state == "failed" and (old.error or "").startswith("car answered")):
            return old       # pending, done, or failed without a definite "no" from the car (unknown)
        if self.mission.loaded != script_id:
            raise ValueError(f"script {script_id} is not the one loaded on {self.car} "
                             f"(loaded: {self.mission.loaded}); upload it first")
        op = self.commands.send(now, TAILBOT_CMD_SCRIPT_START, float(script_id), key=("start", script_id))
        self._starts[script_id] = op
        self._emit(now, "start", {"script_id": script_id})
        return op

    def started(self, script_id: int) -> bool:
        return script_id in self._starts

    @property
    def sent_requests(self) -> bool:
        """An upload or a script start was sent, or a command is in flight: the target is fixed from then on."""
        return bool(self.mission.uploads or self._starts or self.commands.busy)

    def abort(self, now: float, script_id: int = 0) -> Op:
        return self.commands.send(now, TAILBOT_CMD_SCRIPT_ABORT, float(script_id), urgent=True,
                                  key=("abort", script_id))

    def arm(self, now: float, force: bool = False) -> Op:
        """Arm; `force` (ArduPilot's 21196) also clears a latched emergency stop: an operator's decision."""
        self._arm_requested = True
        return self.commands.send(now, MAV_CMD_COMPONENT_ARM_DISARM, 1.0,
                                  float(ARM_FORCE_MAGIC) if force else 0.0, key="arm")

    @property
    def estop_latched(self) -> bool:
        """The car reports flight termination (an emergency stop it keeps until a forced arm)."""
        hb = self.health.heartbeat
        return hb is not None and hb.system_status == MAV_STATE_FLIGHT_TERMINATION

    def disarm(self, now: float, force: bool = False) -> Op:
        self._arm_requested = False
        return self.commands.send(now, MAV_CMD_COMPONENT_ARM_DISARM, 0.0,
                                  float(ARM_FORCE_MAGIC) if force else 0.0, key="disarm")

    def set_mode(self, now: float, custom_mode: int) -> Op:
        return self.commands.send(now, MAV_CMD_DO_SET_MODE, 1.0, float(custom_mode), key="mode")

    def emergency_stop(self, now: float) -> Op:
        """Flight termination: motors off now; jumps ahead of every queued command."""
        self._emit(now, "emergency_stop", {})
        self.commands.cancel_all(now, "cancelled by emergency stop")   # no queued start may follow it
        return self.commands.send(now, MAV_CMD_DO_FLIGHTTERMINATION, 1.0, urgent=True, key="estop")

    def command(self, now: float, command: int, *params: float) -> Op:
        return self.commands.send(now, command, *params)

    # --- events ---------------------------------------------------------------------------------
    def drain_events(self) -> list[Event]:
        ev, self._events = self._events, []
        return ev

    def _emit(self, now: float, kind: str, data: dict[str, Any]) -> None:
        self._events.append(Event(now, self.car, kind, data))

    @property
    def lost(self) -> bool:
        return self.health.lost

    @property
    def connected(self) -> bool:
        return self.health.connected


def _next_due(due: float, period: float, now: float) -> float:
    """Keep a fixed cadence (no drift from the caller's step size); restart it after a long pause."""
    nxt = due + period
    return nxt if nxt > now else now + period


def _check_script_id(script_id: int) -> None:
    if not (isinstance(script_id, int) and 0 < script_id < MAX_SCRIPT_ID):
        raise ValueError(f"script id must be an integer in 1..{MAX_SCRIPT_ID - 1}, got {script_id!r}")


def adopt_target(session: CarSession, sysid: int, compid: int) -> None:
    """Point a fresh session at the car found on the link (before any upload or command)."""
    if session.sent_requests:
        raise ValueError("cannot change the target of a session that already sent requests")
    session.target = (sysid, compid)
    for part in (session.params, session.mission, session.commands):
        part.target = session.target

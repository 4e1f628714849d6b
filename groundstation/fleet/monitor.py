"""Execution monitoring, pure: from a car's session state and tracking ages, decide how a script is doing.

Verdicts: "waiting" (not running yet), "running", "done", "failed" (car reported failure/abort or a
fault), "stalled" (running but no progress for `stall_after` s), "link_lost", "tracking_lost"
(no fresh pose of the car or its object for `tracking_lost_after` s while running).
"""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.fleet.session import CarSession
from groundstation.fleet.wire import SCRIPT_ABORTED, SCRIPT_DONE, SCRIPT_FAILED, SCRIPT_RUNNING
from groundstation.fleet.words import fault_words

WAITING, RUNNING, DONE, FAILED, STALLED, LINK_LOST, TRACKING_LOST = (
    "waiting", "running", "done", "failed", "stalled", "link_lost", "tracking_lost")
BAD = (FAILED, STALLED, LINK_LOST, TRACKING_LOST)
MODE_SCRIPT = 1                       # HEARTBEAT custom_mode while the car runs a script


@dataclass(frozen=True)
class MonitorConfig:
    stall_after: float = 5.0          # running with unchanged (segment, progress) for this long
    start_timeout: float = 6.0        # start acknowledged but no "running" status for this long
    tracking_lost_after: float = 1.0  # pose of the car (or its target object) older than this
    start_pose_age: float = 0.5       # a script starts only once the car's pose is at most this old ...
    start_pose_wait: float = 3.0      # ... waiting at most this long for one (then: tracking lost)
    group_start_slack: float = 20.0   # s a group member waits beyond its partners' queued work


@dataclass(frozen=True)
class Verdict:
    state: str
    reason: str = ""


class ScriptWatch:
    """Watches one started script on one car; call `check(now, session, pose_age)` each cycle."""

    def __init__(self, script_id: int, started_at: float, config: MonitorConfig | None = None,
                 needs_tracking: bool = True) -> None:
        self.script_id = script_id
        self.started_at = started_at
        self.config = config or MonitorConfig()
        self.needs_tracking = needs_tracking
        self._mark: tuple[int, float, float] | None = None   # (segment, progress+distance) last changed at
        self._faults_seen: int | None = None
        self.final: Verdict | None = None

    def check(self, now: float, session: CarSession, pose_age: float | None = None) -> Verdict:
        if self.final is not None:
            return self.final
        cfg = self.config
        if self._faults_seen is None:
            self._faults_seen = len(session.faults)
        if session.lost:
            return Verdict(LINK_LOST, f"no message from {session.car} for {session.config.lost_after:g}+ s")
        p = session.progress
        mine = p is not None and p.script_id == self.script_id
        if len(session.faults) > self._faults_seen:
            f = session.faults[-1]
            return self._end(Verdict(FAILED, fault_words(int(f['code']), f.get('detail'))))
        if mine and p is not None:
            if p.state == SCRIPT_DONE:
                return self._end(Verdict(DONE))
            if p.state in (SCRIPT_FAILED, SCRIPT_ABORTED):
                word = "failed" if p.state == SCRIPT_FAILED else "aborted"
                return self._end(Verdict(FAILED, f"script {word} at segment {p.segment} (reason {p.reason})"))
            if p.state == SCRIPT_RUNNING:
                key = (p.segment, round(p.progress, 4) + round(p.distance, 4))
                if self._mark is None or self._mark[:2] != key:
                    self._mark = (key[0], key[1], now)
                if self.needs_tracking and pose_age is not None and pose_age > cfg.tracking_lost_after:
                    return Verdict(TRACKING_LOST, f"pose is {pose_age:.2f} s old")
                if now - self._mark[2] > cfg.stall_after:
                    hb = session.health.heartbeat
                    if hb is not None and hb.custom_mode != MODE_SCRIPT:
                        return Verdict(STALLED, f"car left SCRIPT mode in segment {p.segment} but its final "
                                                "TAILBOT_SCRIPT_STATUS never arrived (outcome unknown)")
                    return Verdict(STALLED, f"no progress in segment {p.segment} for {now - self._mark[2]:.1f} s")
                return Verdict(RUNNING)
        if now - self.started_at > cfg.start_timeout:
            return Verdict(STALLED, f"car never reported script {self.script_id} running")
        return Verdict(WAITING)

    def _end(self, v: Verdict) -> Verdict:
        self.final = v
        return v

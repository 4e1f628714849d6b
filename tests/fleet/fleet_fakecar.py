"""A pymavlink-based fake car for the fleet tests: one car serving MAVLink on tcpin, polled in-line.

It answers heartbeats, the parameter protocol (range-checked like the firmware's table), mission
download (re-requesting on its own timeout), COMMAND_LONG, and reports script progress. Loss on
either direction is seeded and selectable per message name, so retries can be tested.
"""

from __future__ import annotations

import os
import random
import socket
import time
import tty
from collections import deque
from typing import Any

from pymavlink import mavutil

from groundstation.fleet.link import dialect_name

PARAMS = {  # name: (value, min, max)
    "FS_GCS_TIMEOUT": (1.0, 0.1, 30.0), "SPD_DRAG": (0.4, 0.05, 3.0), "SPD_STRIKE": (1.5, 0.1, 4.0),
    "STEER_MAX": (0.45, 0.05, 1.2), "TAIL_LEN": (0.70, 0.05, 3.0), "WHEELBASE": (0.16, 0.03, 1.0),
    "DOCK_RADIUS": (0.40, 0.05, 3.0), "FENCE_X": (2.59, 0.1, 50.0), "FENCE_Y": (2.135, 0.1, 50.0),
    "PP_LOOKAHEAD": (0.15, 0.02, 2.0), "OBJ_STOP_MIN": (0.05, 0.0, 5.0), "SR_POSE_HZ": (10.0, 0.0, 50.0),
}


class PtyCarEnd:
    """The car's end of a pty pair, with the slice of the mavutil connection API FakeCar uses."""

    def __init__(self, sysid: int) -> None:
        dialect_name()
        mavutil.set_dialect("tailbot")
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        os.set_blocking(self.master, False)
        self.mav = mavutil.mavlink.MAVLink(self, srcSystem=sysid, srcComponent=1)
        self._pending: deque[Any] = deque()

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def recv_msg(self) -> Any:
        if not self._pending:
            try:
                data = os.read(self.master, 4096)
            except (BlockingIOError, OSError):
                return None
            self._pending.extend(self.mav.parse_buffer(data) or [])
        return self._pending.popleft() if self._pending else None

    def setup_signing(self, key: bytes, sign_outgoing: bool = True) -> None:
        self.mav.signing.secret_key, self.mav.signing.sign_outgoing = key, sign_outgoing

    def close(self) -> None:
        os.close(self.master)
        os.close(self._slave)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakeCar:
    def __init__(self, port: int, sysid: int = 7, seed: int = 1, drop_in: dict[str, float] | None = None,
                 drop_out: dict[str, float] | None = None, seg_time: float = 0.2, key: bytes | None = None,
                 drop_first: dict[str, int] | None = None, conn: Any = None) -> None:
        self.conn = conn or mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", source_system=sysid,
                                                       source_component=1, dialect=dialect_name())
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.mav = self.conn.mav
        self.rng = random.Random(seed)
        self.drop_in = drop_in or {}
        self.drop_out = drop_out or {}
        self.drop_first = dict(drop_first or {})
        self.params = {k: v[0] for k, v in PARAMS.items()}
        self.names = list(PARAMS)
        self.seg_time = seg_time
        self.silent = False
        self.received: dict[str, int] = {}
        self.dropped: dict[str, int] = {}
        self.gcs_heartbeats = 0
        self.poses: list[Any] = []
        self.armed = False
        self.estopped = False
        self.mission: list[Any] | None = None
        self.loaded_id: int | None = None
        self._dl: dict[str, Any] | None = None
        self.runs: dict[int, int] = {}
        self.running: tuple[int, float] | None = None   # script id, start time
        self.state = 0
        self._next_hb = 0.0
        self._next_status = 0.0
        self.now = 0.0

    # --- sending with loss ----------------------------------------------------------------------
    def _send(self, name: str, **fields: Any) -> None:
        if self.silent:
            return
        if self.rng.random() < self.drop_out.get(name, 0.0):
            self.dropped["out:" + name] = self.dropped.get("out:" + name, 0) + 1
            return
        self.mav.send(getattr(self.mav, name.lower() + "_encode")(**fields))

    def poll(self, now: float) -> None:
        self.now = now
        while True:
            m = self.conn.recv_msg()
            if m is None:
                break
            name = m.get_type()
            if name == "BAD_DATA":
                continue
            if self.drop_first.get(name, 0) > 0:
                self.drop_first[name] -= 1
                self.dropped["in:" + name] = self.dropped.get("in:" + name, 0) + 1
                continue
            if self.rng.random() < self.drop_in.get(name, 0.0):
                self.dropped["in:" + name] = self.dropped.get("in:" + name, 0) + 1
                continue
            self.received[name] = self.received.get(name, 0) + 1
            getattr(self, "on_" + name.lower(), lambda _m: None)(m)
        if now >= self._next_hb:
            self._next_hb = now + 1.0
            base = 1 | (128 if self.armed else 0)
            self._send("HEARTBEAT", type=10, autopilot=0, base_mode=base, custom_mode=1 if self.running else 0,
                       system_status=4)
        if self._dl is not None and now >= self._dl["deadline"]:
            self._request(self._dl["next"])
        if self.running is not None:
            sid, t0 = self.running
            n = len(self.mission or []) - 1
            seg = min(int((now - t0) / self.seg_time), n)
            if seg >= n:
                self.state, self.running = 3, None
                self._status(sid, n - 1, n, 1.0)
            elif now >= self._next_status:
                self._next_status = now + 0.2
                self._status(sid, seg, n, ((now - t0) % self.seg_time) / self.seg_time)

    def _status(self, sid: int, seg: int, n: int, progress: float) -> None:
        self._send("TAILBOT_SCRIPT_STATUS", script_id=sid, progress=progress, distance=0.0, segment=seg,
                   n_segments=n, state=self.state, reason=0)

    # --- handlers -------------------------------------------------------------------------------
    def on_heartbeat(self, m: Any) -> None:
        self.gcs_heartbeats += 1

    def on_tailbot_pose(self, m: Any) -> None:
        self.poses.append(m)

    def _param(self, i: int) -> None:
        name = self.names[i]
        self._send("PARAM_VALUE", param_id=name.encode(), param_value=self.params[name], param_type=9,
                   param_count=len(self.names), param_index=i)

    def on_param_request_list(self, m: Any) -> None:
        for i in range(len(self.names)):
            self._param(i)

    def on_param_request_read(self, m: Any) -> None:
        if m.param_index >= 0:
            self._param(m.param_index)
        elif m.param_id in self.params:
            self._param(self.names.index(m.param_id))

    def on_param_set(self, m: Any) -> None:
        name = m.param_id
        if name not in PARAMS:
            return
        lo, hi = PARAMS[name][1:]
        if lo <= m.param_value <= hi:
            self.params[name] = m.param_value
        self._param(self.names.index(name))     # echo: the new value, or the unchanged one

    def on_mission_count(self, m: Any) -> None:
        self._dl = {"count": m.count, "items": {}, "next": 0, "deadline": 0.0}
        self._request(0)

    def _request(self, seq: int) -> None:
        assert self._dl is not None
        self._dl["next"], self._dl["deadline"] = seq, self.now + 0.3
        self._send("MISSION_REQUEST_INT", target_system=255, target_component=190, seq=seq, mission_type=0)

    def on_mission_item_int(self, m: Any) -> None:
        dl = self._dl
        if dl is None or m.seq != dl["next"]:
            return
        dl["items"][m.seq] = m
        if m.seq + 1 < dl["count"]:
            self._request(m.seq + 1)
            return
        self.mission = [dl["items"][i] for i in range(dl["count"])]
        self.loaded_id = int(self.mission[0].param1)
        self.state = 1
        self._dl = None
        self._send("MISSION_ACK", target_system=255, target_component=190, type=0, mission_type=0)
        self._status(self.loaded_id, 0, len(self.mission) - 1, 0.0)     # like the firmware: state changed

    def on_command_long(self, m: Any) -> None:
        result = 0
        if m.command == 31050:
            sid = int(m.param1)
            if sid != self.loaded_id:
                result = 2
            elif self.runs.get(sid, 0) == 0:        # a script id runs at most once
                self.runs[sid] = 1
                self.running, self.state = (sid, self.now), 2
        elif m.command == 31051:
            self.running, self.state = None, 5
        elif m.command == 400:
            self.armed = m.param1 == 1
        elif m.command == 185:
            self.estopped, self.running, self.armed = True, None, False
        else:
            result = 3
        self._send("COMMAND_ACK", command=m.command, result=result)

    def close(self) -> None:
        self.conn.close()


def drive(parts: list[Any], until: Any, t0: float = 0.0, dt: float = 0.01, limit: float = 30.0) -> float:
    """Advance simulated time in `dt` steps polling every part (in-process, real sockets) until `until()`."""
    t = t0
    while t - t0 < limit:
        for p in parts:
            p.poll(t)
        if until():
            return t
        t += dt
        time.sleep(0.0002)
    raise AssertionError(f"condition not met within {limit} s of simulated time")


def script_items(script_id: int, n: int = 3) -> list[dict]:
    """Mission items of a small script: header + n LINE segments (no protocol/script.py needed)."""
    head = {"command": 31020, "param1": float(script_id), "param2": float(n), "param3": -1.0, "param4": 0.0,
            "x": 0, "y": 0, "z": 0.0}
    segs = [{"command": 31000, "param1": 0.4, "param2": 0.0, "param3": 5.0, "param4": 0.0,
             "x": 1000 * (i + 1), "y": 0, "z": 0.0} for i in range(n)]
    return [head] + segs

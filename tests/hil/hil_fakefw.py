"""In-process test double of a firmware process (docs/interfaces.md §4 semantics, no subprocess).

It drives a fixed speed/steer pattern from the sim time it is given, echoes UART bytes back, and
records what it saw, so orchestrator tests do not depend on the real firmware's behaviour.
"""

from __future__ import annotations

import math


class FakeFirmware:
    def __init__(self, robot_id: str, sysid: int, data_dir, tick_us: int = 10000):
        self.robot_id, self.sysid, self.tick_us = robot_id, sysid, tick_us
        self.ticks: list[int] = []
        self.rx = b""
        self.boots = 0
        self.closed = False
        self.sensors: list[dict] = []

    def start(self) -> dict:
        self.boots += 1
        return {"hello": "tailbot", "tick_us": self.tick_us, "sysid": self.sysid}

    def tick(self, t_us: int, sensors: dict, rx: bytes = b"") -> tuple[dict, bytes]:
        self.ticks.append(t_us)
        self.sensors.append(sensors)
        self.rx += rx
        t = t_us * 1e-6
        speed = 0.5 if self.sysid == 1 else 0.3
        return {"speed": speed, "steer": 0.4 * math.sin(t), "hook": 0, "led": 0}, bytes(rx)

    def reboot(self) -> dict:
        return self.start()

    def close(self) -> None:
        self.closed = True


def factory(created: list | None = None):
    def make(robot_id, sysid, data_dir):
        fw = FakeFirmware(robot_id, sysid, data_dir)
        if created is not None:
            created.append(fw)
        return fw

    return make

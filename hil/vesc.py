"""A tiny ground-side model of a VESC-style CAN ESC on a python-can bus (e.g. the virtual bus).

Why: the firmware's `can` HAL backend (firmware/hal/can_backend.py) must be exercised against
something that speaks the same frames as the real ESC: 29-bit ids (command << 8 | controller id),
big-endian payloads, SET_DUTY / SET_CURRENT / SET_RPM in, STATUS and STATUS_5 out.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import can

CMD_SET_DUTY = 0
CMD_SET_CURRENT = 1
CMD_SET_RPM = 3
CMD_STATUS = 9
CMD_STATUS_5 = 27


@dataclass(frozen=True)
class VescParams:
    """Motor/ESC constants of the model."""

    esc_id: int = 1
    erpm_max: float = 30000.0
    tau: float = 0.1              # s, first-order eRPM response
    volts: float = 7.4
    amps_per_erpm_s: float = 2e-4  # current drawn per eRPM/s of acceleration, plus a load term
    load_amps: float = 0.3
    status_hz: float = 50.0


class VescModel:
    """Answers set-points with a first-order eRPM response and periodic STATUS frames."""

    def __init__(self, bus: can.BusABC, params: VescParams | None = None) -> None:
        self.bus = bus
        self.p = params or VescParams()
        self.erpm = 0.0
        self.target = 0.0
        self.amps = 0.0
        self.duty = 0.0
        self.tach = 0.0
        self._next_status = 0.0
        self.time = 0.0
        self.frames_in = 0

    def _handle(self, msg: can.Message) -> None:
        if not msg.is_extended_id or (msg.arbitration_id & 0xFF) != self.p.esc_id:
            return
        cmd = msg.arbitration_id >> 8
        data = bytes(msg.data)
        if cmd == CMD_SET_RPM and len(data) >= 4:
            self.target = max(-self.p.erpm_max, min(self.p.erpm_max, struct.unpack(">i", data[:4])[0]))
        elif cmd == CMD_SET_DUTY and len(data) >= 4:
            duty = struct.unpack(">i", data[:4])[0] / 100000.0
            self.target = max(-1.0, min(1.0, duty)) * self.p.erpm_max
        elif cmd == CMD_SET_CURRENT and len(data) >= 4:
            self.target = 0.0 if struct.unpack(">i", data[:4])[0] == 0 else self.target
        else:
            return
        self.frames_in += 1

    def step(self, dt: float) -> None:
        while (msg := self.bus.recv(timeout=0)) is not None:
            self._handle(msg)
        a = 1.0 - math.exp(-dt / self.p.tau)
        d = (self.target - self.erpm) * a
        self.erpm += d
        self.tach += self.erpm / 60.0 * 6.0 * dt
        self.amps = abs(d / dt) * self.p.amps_per_erpm_s + (self.p.load_amps if self.erpm else 0.0)
        self.duty = self.erpm / self.p.erpm_max
        self.time += dt
        if self.time >= self._next_status:
            self._next_status = self.time + 1.0 / self.p.status_hz
            self._send(CMD_STATUS, struct.pack(">ihh", int(self.erpm), int(self.amps * 10), int(self.duty * 1000)))
            self._send(CMD_STATUS_5, struct.pack(">ihh", int(self.tach), int(self.p.volts * 10), 0))

    def _send(self, cmd: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=(cmd << 8) | self.p.esc_id, data=data, is_extended_id=True))


class FirmwareBus:
    """Adapts a python-can bus to the firmware's CAN bus interface: send(can_id, data), recv()."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus

    def send(self, can_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=True))

    def recv(self) -> tuple[int, bytes] | None:
        msg = self.bus.recv(timeout=0)
        if msg is None:
            return None
        return msg.arbitration_id, bytes(msg.data)

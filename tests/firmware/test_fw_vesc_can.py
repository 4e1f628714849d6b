"""The firmware's `can` HAL backend (run under CPython here) against the ground-side VESC model on a
python-can virtual bus: set-points go out as SET_RPM, odometry and telemetry come back from STATUS."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import can
import pytest

from hil.vesc import FirmwareBus, VescModel, VescParams

ROOT = Path(__file__).resolve().parent.parent.parent
FW_MODULES = ("hal", "hal.machine_backend", "hal.can_backend")


@pytest.fixture()
def can_backend():
    saved = {k: sys.modules.pop(k) for k in FW_MODULES if k in sys.modules}
    sys.path.insert(0, str(ROOT / "firmware"))
    try:
        from hal import can_backend as cb

        yield cb
    finally:
        sys.path.remove(str(ROOT / "firmware"))
        for k in FW_MODULES:
            sys.modules.pop(k, None)
        sys.modules.update(saved)


class _Mach:
    """Just enough of `machine` for the non-CAN devices of the can board."""

    class Pin:
        IN = OUT = PULL_UP = IRQ_RISING = 0

        def __init__(self, *a, **k):
            pass

        def value(self, v=None):
            return 0

        def irq(self, **k):
            pass

    class PWM:
        def __init__(self, pin, freq=50):
            self.ns = 0

        def duty_ns(self, ns):
            self.ns = ns

    class ADC:
        def __init__(self, pin):
            pass

        def read_u16(self):
            return 0

    class I2C:
        def __init__(self, *a, **k):
            pass

        def writeto_mem(self, *a):
            raise OSError("no IMU")

    class UART:
        def __init__(self, *a, **k):
            pass

        def any(self):
            return 0

        def write(self, d):
            pass


def test_firmware_can_drive_against_vesc_model(can_backend, tmp_path: Path) -> None:
    cfg = json.loads((ROOT / "firmware/boards/esp32_can.json").read_text())
    channel = f"tb-{tmp_path.name}"
    car_bus = can.Bus(interface="virtual", channel=channel)
    esc_bus = can.Bus(interface="virtual", channel=channel)
    try:
        h = can_backend.make(cfg, str(tmp_path), mach=_Mach(), bus=FirmwareBus(car_bus))
        model = VescModel(esc_bus, VescParams(esc_id=cfg["can"]["esc_id"]))
        t_us = 0
        for _ in range(100):                     # 1 s at 100 Hz, 1 m/s commanded
            h.clock.now_us = lambda t=t_us: t     # sim time for the ESC's odometry integration
            h.drive.set(1.0)
            model.step(0.01)
            h.esc.poll()
            t_us += 10000
        assert model.frames_in == 100
        assert model.target == cfg["vesc"]["erpm_per_mps"]
        assert 8000 < h.esc.rpm <= 9000
        assert abs(h.esc.volts - 7.4) < 1e-6
        assert 0.75 < h.odo.distance() < 0.95, h.odo.distance()
        h.drive.set(0.0)
        for _ in range(100):
            h.clock.now_us = lambda t=t_us: t
            model.step(0.01)
            h.esc.poll()
            t_us += 10000
        assert abs(h.esc.rpm) < 50
        d1 = h.odo.distance()
        assert 0.8 < d1 < 1.05
    finally:
        car_bus.shutdown()
        esc_bus.shutdown()

# can backend: drive through a VESC-style ESC on CAN; steering, IMU, hall, hook, LED, UART as in
# the machine backend. VESC CAN frames use 29-bit ids (command << 8 | controller id) and big-endian
# payloads:  SET_DUTY (0): int32 duty * 1e5   SET_CURRENT (1): int32 mA   SET_RPM (3): int32 erpm
#            STATUS (9): int32 erpm, int16 current * 10, int16 duty * 1000
#            STATUS_5 (27): int32 tachometer, int16 v_in * 10, int16 reserved
# The bus is any object with send(can_id, data) and recv() -> (can_id, data) or None; PybCan wraps a
# pyb.CAN / machine.CAN-style object. The ground-side VESC model (python-can) speaks the same frames.
import struct

import hal
from hal import machine_backend as mb

CMD_SET_DUTY = 0
CMD_SET_CURRENT = 1
CMD_SET_RPM = 3
CMD_STATUS = 9
CMD_STATUS_5 = 27


def frame_id(cmd, esc_id):
    return (cmd << 8) | esc_id


def pack_set_rpm(erpm):
    return struct.pack(">i", int(erpm))


def pack_set_duty(duty):
    return struct.pack(">i", int(duty * 100000))


def unpack_status(data):
    """-> (erpm, amps, duty)"""
    erpm, cur, duty = struct.unpack(">ihh", data[0:8])
    return erpm, cur / 10.0, duty / 1000.0


def unpack_status5(data):
    """-> (tachometer, volts)"""
    tach, vin = struct.unpack(">ih", data[0:6])
    return tach, vin / 10.0


class PybCan:
    """Adapter for pyb.CAN / machine.CAN-style objects (send(data, id, extframe=True), any(0), recv(0))."""

    def __init__(self, can):
        self.can = can
        self.buf = bytearray(8)
        self.lst = [0, 0, 0, 0, memoryview(self.buf)]

    def send(self, can_id, data):
        try:
            self.can.send(data, can_id, timeout=0, extframe=True)
        except OSError:
            pass  # bus off / TX full: the next tick sends again

    def recv(self):
        if not self.can.any(0):
            return None
        r = self.can.recv(0)
        return r[0], r[-1]


class VescDrive(hal.Drive):
    """Speed set-point -> SET_RPM (closed loop in the ESC) or SET_DUTY (open loop)."""

    def __init__(self, bus, cfg, vcfg):
        self.bus = bus
        self.esc_id = cfg.get("esc_id", 1)
        self.mode = vcfg.get("mode", "rpm")
        self.erpm_per_mps = vcfg.get("erpm_per_mps", 9000.0)
        self.duty_per_mps = vcfg.get("duty_per_mps", 0.3)
        self.speed = 0.0

    def set(self, speed):
        self.speed = speed
        if self.mode == "duty":
            d = speed * self.duty_per_mps
            if d > 0.95:
                d = 0.95
            if d < -0.95:
                d = -0.95
            self.bus.send(frame_id(CMD_SET_DUTY, self.esc_id), pack_set_duty(d))
        else:
            self.bus.send(frame_id(CMD_SET_RPM, self.esc_id), pack_set_rpm(speed * self.erpm_per_mps))


class VescEsc(hal.Esc):
    """Telemetry from STATUS / STATUS_5 frames; odometry integrates erpm between STATUS frames."""

    def __init__(self, bus, esc_id, erpm_per_mps, clock):
        self.bus = bus
        self.esc_id = esc_id
        self.k = 1.0 / erpm_per_mps
        self.clock = clock
        self.rpm = 0.0
        self.volts = 0.0
        self.amps = 0.0
        self.odo = 0.0
        self.t_last = None
        self.frames = 0

    def poll(self):
        for _ in range(16):
            r = self.bus.recv()
            if r is None:
                return
            cid, data = r
            if (cid & 0xFF) != self.esc_id:
                continue
            cmd = cid >> 8
            if cmd == CMD_STATUS:
                erpm, amps, _duty = unpack_status(data)
                t = self.clock.now_us()
                if self.t_last is not None:
                    self.odo += self.rpm * self.k * (t - self.t_last) * 1e-6
                self.t_last = t
                self.rpm = erpm
                self.amps = amps
                self.frames += 1
            elif cmd == CMD_STATUS_5:
                _tach, self.volts = unpack_status5(data)


class VescOdometry(hal.Odometry):
    def __init__(self, esc, gyro):
        self.esc = esc
        self.gyro = gyro

    def distance(self):
        return self.esc.odo

    def yaw_rate(self):
        return self.gyro.rate() if self.gyro is not None else 0.0


class CanHal(mb.MachineHal):
    name = "can"

    def __init__(self, store, cfg, mach, bus):
        ccfg = cfg.get("can", {})
        vcfg = cfg.get("vesc", {})
        drive = VescDrive(bus, ccfg, vcfg)
        cfg2 = dict(cfg)
        cfg2.pop("encoder", None)
        mb.MachineHal.__init__(self, store, cfg2, mach, drive=drive)
        self.bus = bus
        self.esc = VescEsc(bus, ccfg.get("esc_id", 1), vcfg.get("erpm_per_mps", 9000.0), self.clock)
        gyro = self.odo.gyro
        self.odo = VescOdometry(self.esc, gyro)


def make(cfg, data_dir, mach=None, bus=None):
    if mach is None:
        import machine as mach
    if bus is None:
        ccfg = cfg.get("can", {})
        can_cls = getattr(mach, "CAN", None)
        if can_cls is None:
            try:
                import pyb

                can_cls = pyb.CAN
            except ImportError:
                raise ValueError("board has no machine.CAN / pyb.CAN; pass a bus object to hal.can_backend.make") from None
        can = can_cls(ccfg.get("id", 0))
        try:
            can.init(can_cls.NORMAL, extframe=True, baudrate=ccfg.get("bitrate", 500000))
        except (AttributeError, TypeError):
            pass
        bus = PybCan(can)
    return CanHal(hal.Store(data_dir), cfg, mach, bus)

# machine and can HAL backends against a stand-in `machine` module, under real MicroPython.
# usage: micropython hal_cases.py ROOT TMPDIR [test_name ...]
import struct
import sys

ROOT = sys.argv[1]
TMP = sys.argv[2]
sys.path.insert(0, ROOT + "/tests/firmware/mp")
import fakehal  # noqa: E402

fakehal.setup(ROOT)
from fakehal import check  # noqa: E402


class FakePin:
    IN = 0
    OUT = 1
    PULL_UP = 2
    IRQ_RISING = 4

    def __init__(self, n, *a, **k):
        self.n = n
        self.v = 0
        self.handler = None

    def value(self, v=None):
        if v is None:
            return self.v
        self.v = v

    def irq(self, trigger=0, handler=None):
        self.handler = handler


class FakePWM:
    def __init__(self, pin, freq=50):
        self.pin = pin
        self.freq = freq
        self.ns = 0

    def duty_ns(self, ns):
        self.ns = ns


class FakeADC:
    def __init__(self, pin):
        self.raw = 0

    def read_u16(self):
        return self.raw << 4


class FakeI2C:
    def __init__(self, *a, **k):
        self.z = 0

    def writeto_mem(self, addr, reg, data):
        pass

    def readfrom_mem_into(self, addr, reg, buf):
        v = self.z & 0xFFFF
        buf[0] = v >> 8
        buf[1] = v & 0xFF


class FakeUART:
    def __init__(self, *a, **k):
        self.inbox = b""
        self.out = bytearray()

    def any(self):
        return len(self.inbox)

    def readinto(self, buf):
        n = min(len(buf), len(self.inbox))
        buf[0:n] = self.inbox[0:n]
        self.inbox = self.inbox[n:]
        return n

    def write(self, data):
        self.out.extend(data)


class FakeWDT:
    def __init__(self, timeout=0):
        self.timeout = timeout
        self.feeds = 0

    def feed(self):
        self.feeds += 1


class Mach:
    Pin = FakePin
    PWM = FakePWM
    ADC = FakeADC
    I2C = FakeI2C
    UART = FakeUART
    WDT = FakeWDT
    resets = 0

    def reset(self):
        Mach.resets += 1


def board():
    import json

    with open(ROOT + "/firmware/boards/esp32_pwm.json") as f:
        return json.load(f)


def test_machine_devices():
    from hal import machine_backend as mb

    h = mb.make(board(), TMP + "/m", mach=Mach())
    h.drive.set(0.0)
    check(h.drive.out.pwm.ns == 1500000, "ESC neutral pulse %d" % h.drive.out.pwm.ns)
    h.drive.set(2.5)
    check(h.drive.out.pwm.ns == 2000000, "ESC full forward")
    h.drive.set(-10.0)
    check(h.drive.out.pwm.ns == 1000000, "ESC reverse clamp")
    h.steer.set(0.1)
    check(h.steer.out.pwm.ns == 1590000, "servo pulse %d" % h.steer.out.pwm.ns)
    enc = h.odo.enc
    for _ in range(400):
        enc.a.handler(enc.a)
    enc.b.v = 1
    for _ in range(100):
        enc.a.handler(enc.a)
    check(abs(h.odo.distance() - 300 * 0.00025) < 1e-9, "encoder distance %r" % h.odo.distance())
    h.odo.gyro.i2c.z = 131 * 90
    check(abs(h.odo.yaw_rate() - 1.5707963) < 1e-4, "gyro scale %r" % h.odo.yaw_rate())
    h.odo.gyro.i2c.z = -131
    check(h.odo.yaw_rate() < 0, "gyro sign")
    adc = h.hall.adc
    for raw, want in ((100, 0), (1500, 1), (3000, 2)):
        adc.raw = raw
        check(h.hall.state() == want, "hall %d -> %d" % (raw, h.hall.state()))
    h.uart.u.inbox = b"\xfd\x01\x02"
    check(bytes(h.uart.read()) == b"\xfd\x01\x02" and h.uart.read() is None, "uart read")
    check(h.wdt.w.timeout == 2000, "watchdog")
    h.hook.set(1)
    check(h.hook.out.pwm.ns == 1900000, "hook on")


def test_machine_app_tick_feeds_watchdog():
    from app import App
    from hal import machine_backend as mb

    h = mb.make(board(), TMP + "/m2", mach=Mach())
    a = App(h, 9)
    for _ in range(3):
        h.begin_tick(a.tick_us)
        a.tick()
        h.end_tick()
    check(h.wdt.w.feeds == 3, "watchdog not fed every tick")
    check(h.uart.u.out[0] == 0xFD, "no MAVLink 2 telemetry on the UART")
    check(h.drive.out.pwm.ns == 1500000, "ESC not neutral")


class FakeBus:
    def __init__(self):
        self.sent = []
        self.inbox = []

    def send(self, cid, data):
        self.sent.append((cid, bytes(data)))

    def recv(self):
        if self.inbox:
            return self.inbox.pop(0)
        return None


def test_can_vesc_frames_and_odometry():
    import json

    from hal import can_backend as cb

    with open(ROOT + "/firmware/boards/esp32_can.json") as f:
        cfg = json.load(f)
    bus = FakeBus()
    h = cb.make(cfg, TMP + "/c", mach=Mach(), bus=bus)
    h.drive.set(0.5)
    cid, data = bus.sent[-1]
    check(cid == (3 << 8) | 1, "SET_RPM id %x" % cid)
    check(struct.unpack(">i", data)[0] == 4500, "erpm %r" % struct.unpack(">i", data))
    h.drive.mode = "duty"
    h.drive.set(-1.0)
    cid, data = bus.sent[-1]
    check(cid == 1 and struct.unpack(">i", data)[0] == -30000, "SET_DUTY")
    # STATUS at 9000 erpm (= 1 m/s) twice, 100 ms apart -> 0.1 m
    h.clock.acc = 0
    st = struct.pack(">ihh", 9000, 25, 300)
    bus.inbox.append(((9 << 8) | 1, st))
    bus.inbox.append(((27 << 8) | 1, struct.pack(">ihh", 1234, 74, 0)))
    bus.inbox.append(((9 << 8) | 2, st))   # another controller: ignored
    h.esc.t_last = None
    h.esc.poll()
    h.esc.t_last -= 100000
    bus.inbox.append(((9 << 8) | 1, st))
    h.esc.poll()
    check(abs(h.odo.distance() - 0.1) < 0.002, "odometry %r" % h.odo.distance())
    check(h.esc.amps == 2.5 and h.esc.volts == 7.4 and h.esc.rpm == 9000, "telemetry")
    check(h.esc.frames == 2, "frames from the wrong controller counted")


fakehal.run_cases(globals(), sys.argv[3:])

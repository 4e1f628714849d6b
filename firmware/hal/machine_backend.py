# machine backend: a car built from plain MicroPython `machine` peripherals.
#   ESC + steering servo + hook servo: machine.PWM (50 Hz, pulse widths from the board file)
#   wheel encoder: Pin IRQ counting on channel A, direction from channel B
#   yaw rate: MPU-6050-style gyro over machine.I2C (register 0x47, 131 LSB per deg/s), bias at boot
#   tail hall sensor: machine.ADC with two thresholds (hooked, docked)
#   radio: machine.UART; watchdog: machine.WDT; reboot: machine.reset()
# `mach` (the machine module) can be passed in so the drivers run against a stand-in in tests.
import math
import time

import hal

try:
    from micropython import const
except ImportError:  # CPython (tests, tooling)
    def const(x):
        return x

_GYRO_ZOUT = const(0x47)
_PWR_MGMT_1 = const(0x6B)
_RAD_PER_LSB = math.pi / 180.0 / 131.0


try:
    _ticks_us = time.ticks_us
    _ticks_diff = time.ticks_diff
    _ticks_add = time.ticks_add
    _sleep_ms = time.sleep_ms
except AttributeError:  # CPython (ground-side tests of the drivers)
    def _ticks_us():
        return time.perf_counter_ns() // 1000

    def _ticks_diff(a, b):
        return a - b

    def _ticks_add(a, b):
        return a + b

    def _sleep_ms(ms):
        time.sleep(ms / 1000.0)


class Servo:
    """A PWM pulse output: pulse(us) with the duty in ns (duty_ns) or u16 as fallback."""

    def __init__(self, mach, pin, freq):
        self.pwm = mach.PWM(mach.Pin(pin), freq=freq)
        self.period_us = 1000000 // freq
        self.us = 0

    def pulse(self, us):
        us = int(us)
        self.us = us
        if hasattr(self.pwm, "duty_ns"):
            self.pwm.duty_ns(us * 1000)
        else:
            self.pwm.duty_u16(us * 65535 // self.period_us)


class PwmDrive(hal.Drive):
    """ESC on a servo pulse: mid = stop, us_max = +mps_full forward, us_min = -mps_full reverse."""

    def __init__(self, mach, cfg):
        self.out = Servo(mach, cfg["pin"], cfg.get("freq", 50))
        self.mid = cfg.get("us_mid", 1500)
        self.lo = cfg.get("us_min", 1000)
        self.hi = cfg.get("us_max", 2000)
        self.full = cfg.get("mps_full", 2.5)
        self.speed = 0.0
        self.set(0.0)

    def set(self, speed):
        self.speed = speed
        if speed >= 0:
            us = self.mid + (self.hi - self.mid) * speed / self.full
        else:
            us = self.mid + (self.mid - self.lo) * speed / self.full
        if us > self.hi:
            us = self.hi
        if us < self.lo:
            us = self.lo
        self.out.pulse(us)


class PwmSteering(hal.Steering):
    def __init__(self, mach, cfg):
        self.out = Servo(mach, cfg["pin"], cfg.get("freq", 50))
        self.mid = cfg.get("us_mid", 1500)
        self.k = cfg.get("us_per_rad", 900) * (-1 if cfg.get("invert") else 1)
        self.angle = 0.0
        self.set(0.0)

    def set(self, angle):
        self.angle = angle
        us = self.mid + self.k * angle
        if us < 800:
            us = 800
        if us > 2200:
            us = 2200
        self.out.pulse(us)


class PwmHook(hal.Hook):
    def __init__(self, mach, cfg):
        self.out = Servo(mach, cfg["pin"], cfg.get("freq", 50))
        self.off = cfg.get("us_off", 1100)
        self.on_us = cfg.get("us_on", 1900)
        self.on = -1
        self.set(0)

    def set(self, on):
        if on != self.on:
            self.on = on
            self.out.pulse(self.on_us if on else self.off)


class Encoder:
    """Quadrature-lite: count rising edges of A in a hard IRQ, sign from B (no allocation)."""

    def __init__(self, mach, cfg):
        self.a = mach.Pin(cfg["pin_a"], mach.Pin.IN, mach.Pin.PULL_UP)
        self.b = mach.Pin(cfg["pin_b"], mach.Pin.IN, mach.Pin.PULL_UP)
        self.m_per_count = cfg.get("m_per_count", 0.00025)
        self.count = 0
        self.a.irq(trigger=mach.Pin.IRQ_RISING, handler=self._irq)

    def _irq(self, pin):
        if self.b.value():
            self.count -= 1
        else:
            self.count += 1


class Gyro:
    def __init__(self, mach, cfg):
        self.i2c = mach.I2C(cfg.get("i2c", 0), scl=mach.Pin(cfg.get("scl", 22)), sda=mach.Pin(cfg.get("sda", 21)))
        self.addr = cfg.get("addr", 0x68)
        self.buf = bytearray(2)
        self.bias = 0.0
        self.ok = True
        try:
            self.i2c.writeto_mem(self.addr, _PWR_MGMT_1, b"\x00")
            s = 0.0
            for _ in range(50):
                s += self.raw()
                _sleep_ms(2)
            self.bias = s / 50
        except OSError:
            self.ok = False

    def raw(self):
        self.i2c.readfrom_mem_into(self.addr, _GYRO_ZOUT, self.buf)
        v = (self.buf[0] << 8) | self.buf[1]
        if v & 0x8000:
            v -= 0x10000
        return v

    def rate(self):
        if not self.ok:
            return 0.0
        try:
            return (self.raw() - self.bias) * _RAD_PER_LSB
        except OSError:
            return 0.0


class MachineOdometry(hal.Odometry):
    def __init__(self, encoder, gyro):
        self.enc = encoder
        self.gyro = gyro

    def distance(self):
        if self.enc is None:
            return 0.0
        return self.enc.count * self.enc.m_per_count

    def yaw_rate(self):
        if self.gyro is None:
            return 0.0
        return self.gyro.rate()


class AdcHall(hal.Hall):
    """One analog hall sensor at the tail end: field strength rises with one magnet (hooked onto the
    own tail) and more with the partner's magnet (docked)."""

    def __init__(self, mach, cfg):
        self.adc = mach.ADC(mach.Pin(cfg["adc"]))
        self.hooked = cfg.get("hooked_min", 1400)
        self.docked = cfg.get("docked_min", 2800)

    def state(self):
        v = self.adc.read_u16() >> 4     # 12-bit
        if v >= self.docked:
            return 2
        if v >= self.hooked:
            return 1
        return 0


class PinLed(hal.Led):
    """1 idle: slow blink, 2 armed: on, 3 running: fast blink, 4 failsafe: very fast blink."""

    def __init__(self, mach, cfg):
        self.pin = mach.Pin(cfg["pin"], mach.Pin.OUT)
        self.value = 0
        self.n = 0

    def set(self, value):
        self.value = value
        self.n += 1
        if value == 2:
            on = 1
        elif value == 3:
            on = (self.n >> 3) & 1
        elif value == 4:
            on = (self.n >> 1) & 1
        elif value == 1:
            on = 1 if (self.n & 127) < 8 else 0
        else:
            on = 0
        self.pin.value(on)


class MachineUart(hal.Uart):
    def __init__(self, mach, cfg):
        self.u = mach.UART(cfg.get("id", 2), baudrate=cfg.get("baud", 57600), tx=cfg.get("tx"), rx=cfg.get("rx"),
                           rxbuf=1024)
        self.buf = bytearray(512)
        self.mv = memoryview(self.buf)

    def read(self):
        if not self.u.any():
            return None
        n = self.u.readinto(self.buf)
        if not n:
            return None
        return self.mv[0:n]

    def write(self, data):
        self.u.write(data)


class MachineClock(hal.Clock):
    """Microseconds since boot from ticks_us, unwrapped; wait() paces the fixed-rate loop."""

    def __init__(self):
        self.last = _ticks_us()
        self.acc = 0
        self.deadline = self.last

    def now_us(self):
        t = _ticks_us()
        self.acc += _ticks_diff(t, self.last)
        self.last = t
        return self.acc

    def wait(self, period_us):
        self.deadline = _ticks_add(self.deadline, period_us)
        left = _ticks_diff(self.deadline, _ticks_us())
        if left < -period_us:
            self.deadline = _ticks_us()     # overran by more than a tick: resync, do not burst
            return
        while left > 0:
            if left > 1500:
                _sleep_ms(1)
            left = _ticks_diff(self.deadline, _ticks_us())


class MachineWdt(hal.Watchdog):
    def __init__(self, mach, ms):
        self.w = mach.WDT(timeout=ms)

    def feed(self):
        self.w.feed()


class MachineHal(hal.Hal):
    name = "machine"

    def __init__(self, store, cfg, mach, drive=None):
        hal.Hal.__init__(self, store)
        self.mach = mach
        self.drive = drive if drive is not None else PwmDrive(mach, cfg["esc"])
        self.steer = PwmSteering(mach, cfg["servo"])
        enc = Encoder(mach, cfg["encoder"]) if "encoder" in cfg else None
        gyro = Gyro(mach, cfg["imu"]) if "imu" in cfg else None
        self.odo = MachineOdometry(enc, gyro)
        if "hall" in cfg:
            self.hall = AdcHall(mach, cfg["hall"])
        if "hook" in cfg:
            self.hook = PwmHook(mach, cfg["hook"])
        if "led" in cfg:
            self.led = PinLed(mach, cfg["led"])
        self.uart = MachineUart(mach, cfg.get("uart", {}))
        self.clock = MachineClock()
        params = store.load("params.json") or {}
        ms = params.get("WDT_MS", 2000) if isinstance(params, dict) else 2000
        if ms and hasattr(mach, "WDT"):
            self.wdt = MachineWdt(mach, int(ms))

    def reboot(self):
        self.drive.stop()
        _sleep_ms(50)      # let the UART drain the COMMAND_ACK
        self.mach.reset()


def make(cfg, data_dir, mach=None):
    if mach is None:
        import machine as mach
    return MachineHal(hal.Store(data_dir), cfg, mach)

# Hardware abstraction: small interfaces, one object per device, and backends registered by name
# (python-can style). A backend module exposes make(cfg, data_dir) -> Hal.
#   machine: PWM servo + ESC, encoder via Pin IRQ, ADC hall, machine.UART, machine.WDT
#   can:     VESC-style CAN ESC (SET_DUTY/SET_RPM, STATUS frames) + machine steering/sensors
#   sim:     docs/interfaces.md section 4, JSON lines over stdin/stdout, lockstep
import os

BACKENDS = {
    "sim": "hal.sim_backend",
    "machine": "hal.machine_backend",
    "can": "hal.can_backend",
}


class Drive:
    """Drive motor / ESC: signed speed set-point in m/s (+ forward)."""

    def set(self, speed):
        self.speed = speed

    def stop(self):
        self.set(0.0)


class Steering:
    """Steering servo: angle in rad, + left."""

    def set(self, angle):
        self.angle = angle


class Odometry:
    """Wheel odometry (cumulative signed distance, m) and IMU yaw rate (rad/s)."""

    def distance(self):
        return 0.0

    def yaw_rate(self):
        return 0.0


class Hall:
    """Tail-end hall sensor: 0 free, 1 hooked, 2 docked."""

    def state(self):
        return 0


class Hook:
    """Hook-arm actuator: 1 armed (catches the tail end), 0 released."""

    def set(self, on):
        self.on = on


class Led:
    """Status LED (an int pattern: 0 off, 1 idle, 2 armed, 3 running, 4 failsafe)."""

    def set(self, value):
        self.value = value


class Uart:
    """Radio/serial byte link. read() -> bytes or None (non-blocking); write(bytes)."""

    def read(self):
        return None

    def write(self, data):
        pass


class Esc:
    """ESC telemetry: rpm, volts, amps (0 when unknown)."""

    rpm = 0.0
    volts = 0.0
    amps = 0.0

    def poll(self):
        pass


class Clock:
    """Monotonic time in microseconds; wait() paces the loop on real boards."""

    def now_us(self):
        return 0

    def wait(self, period_us):
        pass


class Watchdog:
    def feed(self):
        pass


def _join(a, b):
    if a.endswith("/"):
        return a + b
    return a + "/" + b


def makedirs(path):
    if not path or path == "/":
        return
    try:
        os.stat(path)
        return
    except OSError:
        pass
    parent = path.rstrip("/")
    cut = parent.rfind("/")
    if cut > 0:
        makedirs(parent[:cut])
    try:
        os.mkdir(path)
    except OSError:
        pass


class Store:
    """Parameter / state storage: small JSON documents and raw files in a data directory.

    Writes are atomic (temp file + rename) so a reboot mid-write keeps the old copy."""

    def __init__(self, root):
        self.root = root
        makedirs(root)

    def path(self, name):
        return _join(self.root, name)

    def read_bytes(self, name):
        try:
            with open(self.path(name), "rb") as f:
                return f.read()
        except OSError:
            return None

    def write_bytes(self, name, data):
        p = self.path(name)
        tmp = p + ".tmp"
        with open(tmp, "wb") as f:
            f.write(data)
        try:
            os.rename(tmp, p)
        except OSError:
            try:
                os.remove(p)
            except OSError:
                pass
            os.rename(tmp, p)

    def remove(self, name):
        try:
            os.remove(self.path(name))
        except OSError:
            pass

    def load(self, name):
        import json

        raw = self.read_bytes(name)
        if raw is None:
            return None
        try:
            return json.loads(raw)
        except ValueError:
            return None

    def save(self, name, obj):
        import json

        self.write_bytes(name, json.dumps(obj).encode())


class Hal:
    """One car's devices. Backends fill the slots; begin_tick/end_tick frame one control tick."""

    name = "base"
    lockstep = False

    def __init__(self, store):
        self.store = store
        self.drive = Drive()
        self.steer = Steering()
        self.odo = Odometry()
        self.hall = Hall()
        self.hook = Hook()
        self.led = Led()
        self.uart = Uart()
        self.esc = Esc()
        self.clock = Clock()
        self.wdt = Watchdog()
        self.drive.set(0.0)
        self.steer.set(0.0)
        self.hook.set(0)
        self.led.set(0)

    def begin_tick(self, period_us):
        """Wait for the next tick and sample inputs; False means shut down."""
        self.clock.wait(period_us)
        self.esc.poll()
        return True

    def end_tick(self):
        """Push actuator outputs (the drive/steer/hook objects already hold them)."""

    def reboot(self):
        raise SystemExit(0)

    def log(self, text):
        import sys

        sys.stderr.write(text + "\n")


def make(cfg, data_dir):
    """Build the Hal for a board config dict ({"backend": name, ...})."""
    backend = cfg.get("backend", "sim")
    mod_name = BACKENDS.get(backend)
    if mod_name is None:
        raise ValueError("unknown HAL backend %r (choose one of %s)" % (backend, ", ".join(sorted(BACKENDS))))
    mod = __import__(mod_name, None, None, ["make"])
    return mod.make(cfg, data_dir)

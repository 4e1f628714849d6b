# MicroPython test helper: a HAL whose devices are a kinematic bicycle car, plus a driver that
# plays the ground station (GCS heartbeats, tracker poses) through the real codec.
import math
import sys


def setup(root):
    for p in (root + "/firmware", root):
        if p not in sys.path:
            sys.path.insert(0, p)


class Car:
    def __init__(self, x=0.0, y=0.0, th=0.0, wheelbase=0.16):
        self.x = x
        self.y = y
        self.th = th
        self.v = 0.0
        self.odo = 0.0
        self.gyro = 0.0
        self.L = wheelbase

    def step(self, speed, steer, dt):
        self.v += (speed - self.v) * 0.5
        om = self.v * math.tan(steer) / self.L
        mid = self.th + 0.5 * om * dt
        self.x += self.v * dt * math.cos(mid)
        self.y += self.v * dt * math.sin(mid)
        self.th = math.atan2(math.sin(self.th + om * dt), math.cos(self.th + om * dt))
        self.odo += self.v * dt
        self.gyro = om


def make_hal(data_dir, x=0.0, y=0.0, th=0.0):
    import hal

    class FakeClock(hal.Clock):
        def __init__(self):
            self.t = 0

        def now_us(self):
            return self.t

    class FakeOdo(hal.Odometry):
        def __init__(self, car):
            self.car = car

        def distance(self):
            return self.car.odo

        def yaw_rate(self):
            return self.car.gyro

    class FakeHall(hal.Hall):
        value = 0

        def state(self):
            return self.value

    class FakeUart(hal.Uart):
        def __init__(self):
            self.rx = bytearray()
            self.tx = bytearray()

        def read(self):
            if not self.rx:
                return None
            d = bytes(self.rx)
            self.rx = bytearray()
            return d

        def write(self, data):
            self.tx.extend(data)

    class FakeHal(hal.Hal):
        name = "fake"

        def __init__(self):
            hal.Hal.__init__(self, hal.Store(data_dir))
            self.car = Car(x, y, th)
            self.clock = FakeClock()
            self.odo = FakeOdo(self.car)
            self.hall = FakeHall()
            self.uart = FakeUart()
            self.quiet = True

        def log(self, text):
            if not self.quiet:
                sys.stderr.write(text + "\n")

    return FakeHal()


class Ground:
    """Plays GCS + tracker: heartbeats at hb_hz, own pose at pose_hz, object/partner on request."""

    def __init__(self, app, hal, hb_hz=2.0, pose_hz=20.0):
        from protocol import codec

        self.app = app
        self.hal = hal
        self.gcs = codec.Packer(255, 190)
        self.trk = codec.Packer(254, 197)
        self.parser = codec.Parser()
        self.hb_hz = hb_hz
        self.pose_hz = pose_hz
        self.next_hb = 0
        self.next_pose = 0
        self.obj = None       # (x, y, flags)
        self.partner = None   # (x, y, theta, vx, vy)
        self.msgs = []
        self.tick_us = app.tick_us

    def send(self, name, **kw):
        self.hal.uart.rx.extend(self.gcs.pack(name, **kw))

    def command(self, cmd, p1=0.0, p2=0.0, p3=0.0):
        self.send("COMMAND_LONG", target_system=self.app.sysid, target_component=1, command=cmd,
                  param1=p1, param2=p2, param3=p3)

    def tick(self):
        h = self.hal
        t = h.clock.t
        if self.hb_hz > 0 and t >= self.next_hb:
            self.next_hb = t + int(1e6 / self.hb_hz)
            self.send("HEARTBEAT", type=6, autopilot=8)
        if self.pose_hz > 0 and t >= self.next_pose:
            self.next_pose = t + int(1e6 / self.pose_hz)
            c = h.car
            h.uart.rx.extend(self.trk.pack("TAILBOT_POSE", time_usec=t, x=c.x, y=c.y, theta=c.th, entity=0, flags=1))
            if self.obj is not None:
                h.uart.rx.extend(self.trk.pack("TAILBOT_POSE", time_usec=t, x=self.obj[0], y=self.obj[1],
                                               entity=1, flags=self.obj[2]))
            if self.partner is not None:
                p = self.partner
                h.uart.rx.extend(self.trk.pack("TAILBOT_POSE", time_usec=t, x=p[0], y=p[1], theta=p[2],
                                               vx=p[3], vy=p[4], entity=2, flags=1))
        self.app.tick()
        c = h.car
        c.step(h.drive.speed, h.steer.angle, self.tick_us * 1e-6)
        h.clock.t = t + self.tick_us
        if h.uart.tx:
            self.parser.feed(bytes(h.uart.tx))
            h.uart.tx = bytearray()
            while True:
                m = self.parser.get()
                if m is None:
                    break
                self.msgs.append(m)

    def run(self, seconds, until=None):
        n = int(seconds * 1e6 / self.tick_us)
        for _ in range(n):
            self.tick()
            if until is not None and until():
                return True
        return False

    def take(self, name):
        out = [m for m in self.msgs if m.name == name]
        self.msgs = [m for m in self.msgs if m.name != name]
        return out


def check(cond, what):
    if not cond:
        raise AssertionError(what)


def run_cases(g, names):
    """Run the named test_* functions of a case module (all of them when none are named)."""
    if not names:
        names = [k for k in g if k.startswith("test_")]
    for name in names:
        g[name]()
        print("PASS", name)

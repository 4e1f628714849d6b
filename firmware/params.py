# Declared parameter table (ArduPilot style): name, default, min, max, units, is_int, doc.
# Persisted as JSON (only the values) in the data dir; served over the MAVLink PARAM protocol.
# MicroPython-compatible: no typing/dataclasses.
import math

FILE = "params.json"

# name (<= 16 chars), default, min, max, units, is_int, description
TABLE = (
    ("SYSID_THISMAV", 1, 1, 250, "", 1, "MAVLink system id of this car (takes effect on reboot)"),
    ("FS_GCS_TIMEOUT", 1.0, 0.1, 30.0, "s", 0, "no GCS heartbeat for this long -> stop and report"),
    ("FS_POSE_TIMEOUT", 1.0, 0.05, 10.0, "s", 0, "no pose feedback while running for this long -> stop"),
    ("SPD_DRAG", 0.4, 0.05, 3.0, "m/s", 0, "default speed for drag/line/arc segments (speed 0)"),
    ("SPD_STRIKE", 1.5, 0.1, 4.0, "m/s", 0, "default speed for strike segments (speed 0)"),
    ("SPD_MAX", 2.0, 0.1, 5.0, "m/s", 0, "hard limit on commanded speed"),
    ("SPD_ACCEL", 3.0, 0.1, 20.0, "m/s/s", 0, "slew limit on the speed command"),
    ("STEER_MAX", 0.45, 0.05, 1.2, "rad", 0, "steering lock (limit on the steering command)"),
    ("STEER_RATE", 6.0, 0.1, 50.0, "rad/s", 0, "slew limit on the steering command"),
    ("WHEELBASE", 0.16, 0.03, 1.0, "m", 0, "axle distance for the bicycle model"),
    ("TAIL_LEN", 0.70, 0.05, 3.0, "m", 0, "chain tail length"),
    ("DOCK_RADIUS", 0.40, 0.05, 3.0, "m", 0, "follower circle radius around the anchor while docking"),
    ("FENCE_ENABLE", 1, 0, 1, "", 1, "1: leaving the fence box stops the script"),
    ("FENCE_X", 2.59, 0.1, 50.0, "m", 0, "fence half-width (arena centred on the origin)"),
    ("FENCE_Y", 2.135, 0.1, 50.0, "m", 0, "fence half-height"),
    ("PP_LOOKAHEAD", 0.15, 0.02, 2.0, "m", 0, "pure-pursuit look-ahead distance"),
    ("PAIR_KP", 1.0, 0.0, 10.0, "1/s", 0, "pair driving: speed gain on the along-track offset error"),
    ("POSE_BLEND", 1.0, 0.0, 1.0, "", 0, "weight of a pose fix against the dead-reckoned pose"),
    ("POSE_LAG", 0.0, 0.0, 0.5, "s", 0, "age of a pose fix on arrival; fixes are moved forward by it"),
    ("OBJ_STOP_MIN", 0.05, 0.0, 5.0, "m", 0, "min segment distance before 'object stopped' counts"),
    ("SIGN_REQUIRE", 1, 0, 1, "", 1, "with a signing key: 1 rejects unsigned frames"),
    ("SR_POSE_HZ", 10.0, 0.0, 50.0, "Hz", 0, "rate of TAILBOT_POSE (own estimate) telemetry"),
    ("SR_STATUS_HZ", 5.0, 0.0, 50.0, "Hz", 0, "rate of TAILBOT_SCRIPT_STATUS while running"),
    ("TICK_HZ", 100, 10, 500, "Hz", 1, "control loop rate (takes effect on reboot)"),
    ("WDT_MS", 2000, 0, 60000, "ms", 1, "hardware watchdog timeout (0 off; machine boards only)"),
)

INDEX = {}
for _i in range(len(TABLE)):
    INDEX[TABLE[_i][0]] = _i


def check(name, value):
    """Return (value, None) when acceptable, else (None, reason)."""
    i = INDEX.get(name)
    if i is None:
        return None, "unknown parameter " + name
    row = TABLE[i]
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None, name + " must be a number"
    if not math.isfinite(v):
        return None, name + " must be finite"
    if v < row[2] or v > row[3]:
        return None, "%s=%g out of range [%g, %g]" % (name, v, row[2], row[3])
    if row[5]:
        if v != int(v):
            return None, name + " must be an integer"
        v = int(v)
    return v, None


class Params:
    """Values of TABLE with attribute-free access by name; persisted through a store (hal.Store)."""

    def __init__(self, store=None, log=None):
        self.store = store
        self.log = log
        self.values = [row[1] for row in TABLE]
        if store is not None:
            self.load()

    def load(self):
        data = self.store.load(FILE)
        if not isinstance(data, dict):
            return
        for name in data:
            v, err = check(name, data[name])
            if err is not None:
                if self.log:
                    self.log("params.json: ignoring " + err)
                continue
            self.values[INDEX[name]] = v

    def save(self):
        if self.store is None:
            return
        out = {}
        for i in range(len(TABLE)):
            if self.values[i] != TABLE[i][1]:
                out[TABLE[i][0]] = self.values[i]
        self.store.save(FILE, out)

    def get(self, name):
        return self.values[INDEX[name]]

    def set(self, name, value, persist=True):
        """Validate and set; returns None on success or a reason string."""
        v, err = check(name, value)
        if err is not None:
            return err
        self.values[INDEX[name]] = v
        if persist:
            self.save()
        return None

    def count(self):
        return len(TABLE)

    def name(self, i):
        return TABLE[i][0]

    def is_int(self, i):
        return TABLE[i][5]

# Declared parameter table (ArduPilot style): name, default, min, max, is_int. Units and meanings
# are documented in firmware/README.md (not carried in the car's RAM).
# Persisted as JSON (only the values) in the data dir; served over the MAVLink PARAM protocol.
# MicroPython-compatible: no typing/dataclasses.
import math

FILE = "params.json"

# name (<= 16 chars), default, min, max, is_int
TABLE = (
    ("SYSID_THISMAV", 1, 1, 250, 1),
    ("FS_GCS_TIMEOUT", 1.0, 0.1, 30.0, 0),
    ("FS_POSE_TIMEOUT", 1.0, 0.05, 10.0, 0),
    ("SPD_DRAG", 0.4, 0.05, 3.0, 0),
    ("SPD_STRIKE", 1.5, 0.1, 4.0, 0),
    ("SPD_MAX", 2.0, 0.1, 5.0, 0),
    ("SPD_ACCEL", 3.0, 0.1, 20.0, 0),
    ("STEER_MAX", 0.45, 0.05, 1.2, 0),
    ("STEER_RATE", 6.0, 0.1, 50.0, 0),
    ("WHEELBASE", 0.16, 0.03, 1.0, 0),
    ("TAIL_LEN", 0.70, 0.05, 3.0, 0),
    ("DOCK_RADIUS", 0.40, 0.05, 3.0, 0),
    ("FENCE_ENABLE", 1, 0, 1, 1),
    ("FENCE_X", 2.59, 0.1, 50.0, 0),
    ("FENCE_Y", 2.135, 0.1, 50.0, 0),
    ("PP_LOOKAHEAD", 0.15, 0.02, 2.0, 0),
    ("PAIR_KP", 1.0, 0.0, 10.0, 0),
    ("POSE_BLEND", 1.0, 0.0, 1.0, 0),
    ("POSE_LAG", 0.0, 0.0, 0.5, 0),
    ("OBJ_STOP_MIN", 0.05, 0.0, 5.0, 0),
    ("SIGN_REQUIRE", 1, 0, 1, 1),
    ("SR_POSE_HZ", 10.0, 0.0, 50.0, 0),
    ("SR_STATUS_HZ", 5.0, 0.0, 50.0, 0),
    ("TICK_HZ", 100, 10, 500, 1),
    ("WDT_MS", 2000, 0, 60000, 1),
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
    if row[4]:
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
        return TABLE[i][4]

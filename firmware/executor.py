# Motion-script executor: runs a protocol.script.Script segment by segment on top of control.py.
# Each tick: step(now, dt) -> sets cmd_speed (m/s), cmd_steer (rad), cmd_hook. Exactly-once
# execution of script ids is kept in a journal in the data dir (survives reboots).
try:
    from micropython import const
except ImportError:  # CPython (hil/inproc.py, tests)
    def const(x):
        return x

import math

from control import circle_angle, line_progress, pursue_point, steer_for_curvature, wrap

# dialect constants (protocol/tailbot.xml; tests/firmware/test_fw_budget.py checks them)
_TAILBOT_FAULT_TIMEOUT = const(1)

IDLE = const(0)
LOADED = const(1)
RUNNING = const(2)
DONE = const(3)
FAILED = const(4)
ABORTED = const(5)

SEG_LINE = const(31000)
SEG_ARC = const(31001)
SEG_STRIKE = const(31002)
SEG_WIND = const(31003)
SEG_UNWIND = const(31004)
SEG_SPLIT = const(31006)
SEG_HOLD = const(31008)
SEG_HOOK = const(31009)

END_DISTANCE = const(0)
END_OBJECT_STOPPED = const(1)
END_DOCKED = const(2)
END_UNDOCKED = const(3)
END_HOOKED = const(4)
END_UNHOOKED = const(5)
END_TIME = const(6)

HALL_DEBOUNCE = 3      # ticks a hall end condition must hold
HOOK_SETTLE = 0.2      # s for the hook arm to move
APPROACH_GAIN = 3.0    # 1/s: speed limit near a stop point = gain * remaining distance ...
APPROACH_MIN = 0.05    # m/s  ... but never below this
JOURNAL = "exec.json"
JOURNAL_KEEP = 64

KIND_NAMES = {
    SEG_LINE: "line", SEG_ARC: "arc", SEG_STRIKE: "strike", SEG_WIND: "wind", SEG_UNWIND: "unwind",
    SEG_SPLIT: "split", SEG_HOLD: "hold", SEG_HOOK: "hook",
}


class Journal:
    """Script ids that have started (exactly-once across retransmission and reboot) + boot count."""

    def __init__(self, store):
        self.store = store
        self.runs = {}
        self.order = []
        self.boot = 0
        data = store.load(JOURNAL) if store is not None else None
        if isinstance(data, dict):
            self.boot = int(data.get("boot", 0))
            for pair in data.get("runs", []):
                self.runs[int(pair[0])] = int(pair[1])
                self.order.append(int(pair[0]))
        self.running = data.get("running", 0) if isinstance(data, dict) else 0

    def new_boot(self):
        self.boot += 1
        interrupted = self.running
        self.running = 0
        self.save()
        return interrupted

    def has(self, sid):
        return sid in self.runs

    def started(self, sid):
        """Record the start BEFORE any motion (persisted)."""
        if sid not in self.runs:
            self.order.append(sid)
        self.runs[sid] = self.runs.get(sid, 0) + 1
        while len(self.order) > JOURNAL_KEEP:
            old = self.order.pop(0)
            del self.runs[old]
        self.running = sid
        self.save()

    def finished(self):
        if self.running:
            self.running = 0
            self.save()

    def save(self):
        if self.store is None:
            return
        self.store.save(JOURNAL, {"boot": self.boot, "running": self.running,
                                  "runs": [[sid, self.runs[sid]] for sid in self.order]})


class Executor:
    def __init__(self, params, est, obj, partner, sysid, journal, notify=None, fault=None):
        self.p = params
        self.est = est
        self.obj = obj
        self.partner = partner
        self.sysid = sysid
        self.journal = journal
        self.notify = notify      # notify(severity, text)
        self.on_fault = fault     # on_fault(code, detail)
        self.script = None
        self.state = IDLE
        self.reason = 0
        self.index = 0            # 0-based segment index
        self.progress = 0.0
        self.distance = 0.0
        self.cmd_speed = 0.0
        self.cmd_steer = 0.0
        self.cmd_hook = 0
        self.changed = True
        self.seg = None
        self.hall = 0
        self.hall_count = 0
        self.t0 = 0.0
        # every per-segment attribute exists from boot: the instance dict is sized once, so starting
        # a segment never has to grow it (a ~1 kB allocation that can fail on a fragmented board heap)
        self.kind = 0
        self.last_odo = None
        self.geom_done = False
        self.ld = 0.0
        self.wheelbase = 0.0
        self.speed = 0.0
        self.reverse = False
        self.approach = False
        self.ax = self.ay = self.bx = self.by = 0.0
        self.ux = self.uy = self.length = 0.0
        self.cx = self.cy = self.sweep = self.radius = 0.0
        self.dir = 1.0
        self.swept = 0.0
        self.last_ang = 0.0
        self.last_th = 0.0

    # ---- commands -------------------------------------------------------------------------
    def script_id(self):
        if self.script is None:
            return 0
        return self.script.script_id

    def n_segments(self):
        if self.script is None:
            return 0
        return len(self.script.segments)

    def load(self, script):
        """New script from a mission upload; returns None or a reason."""
        if self.state == RUNNING:
            return "script %d is running; abort it first" % self.script_id()
        if self.journal.has(script.script_id):
            return "script id %d already executed; use a new id" % script.script_id
        for i in range(len(script.segments)):
            if script.segments[i].kind not in KIND_NAMES:
                return ("segment %d: kind %d (DOCK/PAIR) is not run by this firmware; dock with LINE/ARC "
                        "segments ending DOCKED and a HOLD on the anchor" % (i + 1, script.segments[i].kind))
        self.script = script
        self.state = LOADED
        self.reason = 0
        self.index = 0
        self.progress = 0.0
        self.distance = 0.0
        self.changed = True
        return None

    def clear(self):
        if self.state == RUNNING:
            return "script %d is running" % self.script_id()
        self.script = None
        self.state = IDLE
        self.changed = True
        return None

    def start(self, sid, now):
        """Returns (accepted, duplicate, reason). A duplicate start of the current id is idempotent."""
        if self.script is not None and sid == self.script.script_id and self.state in (RUNNING, DONE, FAILED, ABORTED):
            return True, True, None
        if self.journal.has(sid):
            return False, False, "script id %d already executed" % sid
        if self.script is None or self.state != LOADED:
            return False, False, "no script loaded"
        if sid != self.script.script_id:
            return False, False, "script %d is not loaded (loaded: %d)" % (sid, self.script.script_id)
        self.journal.started(sid)
        self.state = RUNNING
        self.reason = 0
        self.index = 0
        self._begin(now)
        self.changed = True
        return True, False, None

    def abort(self, state, code):
        """Stop the running script (state ABORTED or FAILED with a fault code)."""
        if self.state != RUNNING:
            return False
        self.state = state
        self.reason = code
        self._stop()
        self.journal.finished()
        self.changed = True
        if state == FAILED and self.on_fault is not None:
            self.on_fault(code, self.index + 1)
        return True

    def _stop(self):
        self.cmd_speed = 0.0
        self.cmd_steer = 0.0

    # ---- segment lifecycle ---------------------------------------------------------------
    def _speed(self, seg, default):
        v = seg.speed
        if v == 0.0:
            return default
        return v

    def _begin(self, now):
        # segment geometry: the motion model's car part (protocol.script.turn / split_target, see
        # protocol/motion.py); loaded at boot (main.py BOOT_IMPORTS), so no extra heap here
        from protocol import script as S

        seg = self.script.segments[self.index]
        self.seg = seg
        self.kind = seg.kind
        self.t0 = now
        self.progress = 0.0
        self.distance = 0.0
        self.last_odo = None
        self.hall_count = 0
        self.geom_done = False
        est = self.est
        p = self.p
        self.ld = p.get("PP_LOOKAHEAD")
        self.wheelbase = p.get("WHEELBASE")
        k = seg.kind
        self.speed = 0.0
        self.reverse = False
        if k == SEG_LINE or k == SEG_SPLIT:
            self.speed = self._speed(seg, p.get("SPD_DRAG"))
            self.ax = est.x
            self.ay = est.y
            if k == SEG_LINE:
                bx = seg.x
                by = seg.y
            else:
                bx, by = S.split_target(est.x, est.y, est.theta, self.speed, seg.arg, seg.z)
            dx = bx - self.ax
            dy = by - self.ay
            self.length = math.sqrt(dx * dx + dy * dy)
            if self.length > 1e-6:
                self.ux = dx / self.length
                self.uy = dy / self.length
            else:
                self.ux = math.cos(est.theta)
                self.uy = math.sin(est.theta)
            self.bx = bx
            self.by = by
        elif k == SEG_ARC or k == SEG_WIND or k == SEG_UNWIND:
            self.cx = seg.x
            self.cy = seg.y
            self.speed = self._speed(seg, p.get("SPD_DRAG"))
            self.sweep, self.radius, self.dir = S.turn(k, seg.arg, seg.z, est.x, est.y, self.cx, self.cy)
            self.swept = 0.0
            self.last_ang = circle_angle(est, self.cx, self.cy)
        elif k == SEG_STRIKE:
            self.speed = self._speed(seg, p.get("SPD_STRIKE"))
            self.sweep, _, self.dir = S.turn(k, seg.arg, seg.z, est.x, est.y, est.x, est.y)
            self.swept = 0.0
            self.last_th = est.theta
        elif k == SEG_HOOK:
            self.cmd_hook = 1 if seg.speed >= 0.5 else 0
        self.reverse = self.speed < 0.0
        # slow down into the end point when the car stops there (last segment, or a stationary next one)
        nxt = self.script.segments[self.index + 1].kind if self.index + 1 < len(self.script.segments) else None
        self.approach = seg.end == END_DISTANCE and (nxt is None or nxt == SEG_HOLD or nxt == SEG_HOOK)
        if self.notify is not None:
            self.notify(6, "seg %d/%d %s" % (self.index + 1, len(self.script.segments), KIND_NAMES.get(k, "?")))

    def _advance(self, now):
        self.index += 1
        self.changed = True
        if self.index >= len(self.script.segments):
            self.index = len(self.script.segments) - 1
            self.state = DONE
            self.progress = 1.0
            self._stop()
            self.journal.finished()
            if self.notify is not None:
                self.notify(6, "script %d done" % self.script.script_id)
            return
        self._begin(now)

    # ---- per tick ---------------------------------------------------------------------------
    def step(self, now, odo, hall):
        if self.state != RUNNING:
            self._stop()
            return
        if self.last_odo is not None:
            d = odo - self.last_odo
            self.distance += d if d >= 0 else -d
        self.last_odo = odo
        seg = self.seg
        elapsed = now - self.t0
        self._geometry(now, elapsed)
        end = seg.end
        met = False
        if end == END_TIME:
            met = elapsed >= seg.timeout
            if seg.timeout > 0:
                self.progress = min(1.0, elapsed / seg.timeout)
        elif end == END_DISTANCE:
            met = self.geom_done
        elif end == END_OBJECT_STOPPED:
            mind = seg.arg if self.kind == SEG_LINE else self.p.get("OBJ_STOP_MIN")
            obj = self.obj
            met = (self.distance >= mind and obj.fresh(now, self.p.get("FS_POSE_TIMEOUT"))
                   and (obj.flags & 2) != 0)
        else:
            want = False
            if end == END_DOCKED:
                want = hall == 2
            elif end == END_UNDOCKED:
                want = hall != 2
            elif end == END_HOOKED:
                want = hall == 1
            elif end == END_UNHOOKED:
                want = hall == 0
            if want:
                self.hall_count += 1
            else:
                self.hall_count = 0
            met = self.hall_count >= HALL_DEBOUNCE
        if met:
            self._advance(now)
            return
        if end != END_TIME and seg.timeout > 0 and elapsed >= seg.timeout:
            if self.notify is not None:
                self.notify(3, "seg %d timed out after %.1f s" % (self.index + 1, elapsed))
            self.abort(FAILED, _TAILBOT_FAULT_TIMEOUT)

    def _pursue(self, px, py):
        k = pursue_point(self.est, px, py, self.reverse)
        self.cmd_steer = steer_for_curvature(k, self.wheelbase, self.reverse)

    def _geometry(self, now, elapsed):
        k = self.kind
        est = self.est
        if k == SEG_LINE or k == SEG_SPLIT:
            if k == SEG_SPLIT and int(self.seg.arg) == 0:
                self.cmd_speed = 0.0
                self.cmd_steer = 0.0
                self.geom_done = True
                # report the wait like HOLD does, so the ground station sees a live (not stalled) script
                if self.seg.timeout > 0:
                    self.progress = min(1.0, elapsed / self.seg.timeout)
                return
            s = line_progress(est, self.ax, self.ay, self.ux, self.uy)
            if self.length > 1e-6:
                self.progress = max(0.0, min(1.0, s / self.length))
            else:
                self.progress = 1.0
            self.geom_done = s >= self.length
            a = s + self.ld
            if a < self.ld:
                a = self.ld
            self._pursue(self.ax + self.ux * a, self.ay + self.uy * a)
            self.cmd_speed = self.speed
            if self.approach:
                lim = APPROACH_GAIN * (self.length - s)
                if lim < APPROACH_MIN:
                    lim = APPROACH_MIN
                if self.speed > lim:
                    self.cmd_speed = lim
                elif self.speed < -lim:
                    self.cmd_speed = -lim
        elif k == SEG_ARC or k == SEG_WIND or k == SEG_UNWIND:
            ang = circle_angle(est, self.cx, self.cy)
            self.swept += wrap(ang - self.last_ang) * self.dir
            self.last_ang = ang
            total = self.sweep if self.sweep >= 0 else -self.sweep
            if total > 0:
                self.progress = max(0.0, min(1.0, self.swept / total))
            self.geom_done = self.swept >= total
            r = self.radius
            if r < 0.01:
                r = 0.01
            ta = ang + self.dir * self.ld / r
            self._pursue(self.cx + r * math.cos(ta), self.cy + r * math.sin(ta))
            self.cmd_speed = self.speed
        elif k == SEG_STRIKE:
            self.swept += wrap(est.theta - self.last_th) * self.dir
            self.last_th = est.theta
            total = self.sweep if self.sweep >= 0 else -self.sweep
            if total > 0:
                self.progress = max(0.0, min(1.0, self.swept / total))
            self.geom_done = self.swept >= total
            lock = self.p.get("STEER_MAX")
            self.cmd_steer = lock * self.dir * (-1.0 if self.reverse else 1.0)
            self.cmd_speed = self.speed
        elif k == SEG_HOOK:
            self.cmd_speed = 0.0
            self.cmd_steer = 0.0
            self.geom_done = elapsed >= HOOK_SETTLE
            self.progress = min(1.0, elapsed / HOOK_SETTLE)
        else:  # HOLD
            self.cmd_speed = 0.0
            self.cmd_steer = 0.0
            self.geom_done = True
            if self.seg.timeout > 0:
                self.progress = min(1.0, elapsed / self.seg.timeout)

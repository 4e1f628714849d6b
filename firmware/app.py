# The vehicle: one fixed-rate tick = sensors -> link -> executor -> controller -> failsafe ->
# actuators (+ telemetry). Board-independent; the HAL supplies devices and time.
try:
    from micropython import const
except ImportError:  # CPython (hil/inproc.py, tests)
    def const(x):
        return x

import math

try:
    import time
    _ticks_us = time.ticks_us
    _ticks_diff = time.ticks_diff
except AttributeError:  # CPython
    import time

    def _ticks_us():
        return time.perf_counter_ns() // 1000

    def _ticks_diff(a, b):
        return a - b

from control import Estimator, Output, Track
from executor import ABORTED, LOADED, RUNNING, Executor, Journal
from failsafe import Failsafe
from link import Link
from params import Params

# dialect constants (protocol/tailbot.xml; tests/firmware/test_fw_budget.py checks them)
_MAV_CMD_COMPONENT_ARM_DISARM = const(400)
_MAV_CMD_DO_FLIGHTTERMINATION = const(185)
_MAV_CMD_DO_SET_MODE = const(176)
_MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = const(246)
_MAV_MODE_FLAG_AUTO_ENABLED = const(4)
_MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = const(1)
_MAV_MODE_FLAG_SAFETY_ARMED = const(128)
_MAV_RESULT_ACCEPTED = const(0)
_MAV_RESULT_DENIED = const(2)
_MAV_RESULT_UNSUPPORTED = const(3)
_MAV_SEVERITY_INFO = const(6)
_MAV_SEVERITY_WARNING = const(4)
_MAV_STATE_ACTIVE = const(4)
_MAV_STATE_CRITICAL = const(5)
_MAV_STATE_FLIGHT_TERMINATION = const(8)
_MAV_STATE_STANDBY = const(3)
_TAILBOT_CMD_SCRIPT_ABORT = const(31051)
_TAILBOT_CMD_SCRIPT_START = const(31050)
_TAILBOT_FAULT_ESTOP = const(4)
_TAILBOT_FAULT_NOT_ARMED = const(6)
_TAILBOT_FAULT_REBOOT = const(10)
_TAILBOT_MODE_FAILSAFE = const(3)
_TAILBOT_MODE_HOLD = const(2)
_TAILBOT_MODE_IDLE = const(0)
_TAILBOT_MODE_SCRIPT = const(1)

GC_MIN_THRESHOLD = 4096
LED_IDLE = 1
LED_ARMED = 2
LED_RUNNING = 3
LED_FAILSAFE = 4


def _gc_early():
    """Collect after every quarter of the free heap is allocated, not only when it is full: the
    per-tick garbage then stays in the low part of the heap and long-lived objects made mid-run
    (an uploaded script, journal entries) do not end up scattered over all of it, which on a small
    board heap leaves no contiguous block for a frame or a line (fragmentation MemoryError)."""
    try:
        import gc

        gc.collect()
        gc.threshold(max(GC_MIN_THRESHOLD, gc.mem_free() // 4))
    except (ImportError, AttributeError):   # CPython: no gc.threshold (and no need)
        pass


class App:
    def __init__(self, hal, sysid=None):
        self.hal = hal
        self.params = Params(hal.store, hal.log)
        if sysid is not None and sysid != self.params.get("SYSID_THISMAV"):
            err = self.params.set("SYSID_THISMAV", sysid)
            if err:
                raise ValueError(err)
        self.sysid = self.params.get("SYSID_THISMAV")
        self.tick_us = 1000000 // self.params.get("TICK_HZ")
        self.journal = Journal(hal.store)
        interrupted = self.journal.new_boot()
        self.est = Estimator()
        self.obj = Track()
        self.partner = Track()
        self.out = Output()
        self.executor = Executor(self.params, self.est, self.obj, self.partner, self.sysid, self.journal,
                                 notify=self.event, fault=self.fault)
        self.failsafe = Failsafe(self)
        self.link = Link(self)
        self.armed = False
        self.estop = False
        self.mode = _TAILBOT_MODE_IDLE
        self.hall = 0
        self.now = 0.0
        self.now_us = 0
        self.t_boot = None
        self.last_gcs = 0.0
        self.last_t = None
        self.load_permille = 0
        self.reboot_pending = False
        self.ticks = 0
        if interrupted:
            self.event(_MAV_SEVERITY_WARNING, "script %d was interrupted by a reboot" % interrupted)
            self._pending_fault = (_TAILBOT_FAULT_REBOOT, interrupted)
        else:
            self._pending_fault = None
        self.event(_MAV_SEVERITY_INFO, "tailbot sysid %d boot %d" % (self.sysid, self.journal.boot))

    # ---- callbacks used by link / executor / failsafe ------------------------------------
    def event(self, severity, text):
        if hasattr(self, "link"):
            self.link.statustext(severity, text)
        else:
            self.hal.log(text)

    def fault(self, code, detail):
        self.link.fault(int(self.now * 1000) & 0xFFFFFFFF, code, detail)

    def gcs_heartbeat(self, now):
        self.last_gcs = now

    def pose(self, now, entity, x, y, theta, vx, vy, flags):
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
            return
        if entity == 0:
            if flags & 1:
                self.est.fix(now, x, y, theta, self.params.get("POSE_BLEND"), self.params.get("POSE_LAG"))
        elif entity == 1:
            self.obj.set(now, x, y, theta, vx, vy, flags)
        elif entity == 2:
            self.partner.set(now, x, y, theta, vx, vy, flags)

    def param_changed(self, name):
        if name == "SIGN_REQUIRE" and self.link.signing is not None:
            self.link.signing.accept_unsigned = self.params.get("SIGN_REQUIRE") == 0

    def base_mode(self):
        m = _MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            m |= _MAV_MODE_FLAG_SAFETY_ARMED
        if self.executor.state == RUNNING:
            m |= _MAV_MODE_FLAG_AUTO_ENABLED
        return m

    def system_status(self):
        if self.estop:
            return _MAV_STATE_FLIGHT_TERMINATION
        if self.mode == _TAILBOT_MODE_FAILSAFE:
            return _MAV_STATE_CRITICAL
        if self.armed:
            return _MAV_STATE_ACTIVE
        return _MAV_STATE_STANDBY

    def command(self, cmd, ps, now):
        """COMMAND_LONG (params already checked finite) -> (MAV_RESULT, reason or None)."""
        ex = self.executor
        if cmd == _MAV_CMD_COMPONENT_ARM_DISARM:
            if ps[0] == 1.0:
                if self.estop and ps[1] != 21196:
                    return _MAV_RESULT_DENIED, "arm denied: emergency stop latched (force arm 21196 clears it)"
                if now - self.last_gcs > self.params.get("FS_GCS_TIMEOUT"):
                    return _MAV_RESULT_DENIED, "arm denied: no GCS heartbeat"
                self.armed = True
                self.estop = False
                return _MAV_RESULT_ACCEPTED, "armed"
            if ps[0] == 0.0:
                ex.abort(ABORTED, _TAILBOT_FAULT_NOT_ARMED)
                self.armed = False
                self.mode = _TAILBOT_MODE_IDLE
                return _MAV_RESULT_ACCEPTED, "disarmed"
            return _MAV_RESULT_DENIED, "arm/disarm: param1 must be 1 or 0, got %g" % ps[0]
        if cmd == _MAV_CMD_DO_FLIGHTTERMINATION:
            if ps[0] < 0.5:
                return _MAV_RESULT_ACCEPTED, None
            self.estop = True
            self.armed = False
            self.out.stop()
            ex.abort(4, _TAILBOT_FAULT_ESTOP)
            self.mode = _TAILBOT_MODE_FAILSAFE
            return _MAV_RESULT_ACCEPTED, "EMERGENCY STOP"
        if cmd == _TAILBOT_CMD_SCRIPT_START:
            return self.start_script(ps[0], now)
        if cmd == _TAILBOT_CMD_SCRIPT_ABORT:
            if ex.abort(ABORTED, 0):
                self.mode = _TAILBOT_MODE_IDLE
                return _MAV_RESULT_ACCEPTED, "script %d aborted" % ex.script_id()
            return _MAV_RESULT_ACCEPTED, None
        if cmd == _MAV_CMD_DO_SET_MODE:
            mode = ps[1]
            if mode == _TAILBOT_MODE_IDLE:
                ex.abort(ABORTED, 0)
                self.mode = _TAILBOT_MODE_IDLE
                return _MAV_RESULT_ACCEPTED, None
            if mode == _TAILBOT_MODE_HOLD:
                ex.abort(ABORTED, 0)
                self.mode = _TAILBOT_MODE_HOLD
                return _MAV_RESULT_ACCEPTED, None
            if mode == _TAILBOT_MODE_SCRIPT:
                if ex.state != LOADED:
                    return _MAV_RESULT_DENIED, "mode SCRIPT: no script loaded"
                return self.start_script(ex.script_id(), now)
            return _MAV_RESULT_DENIED, "mode %g cannot be set (0 IDLE, 1 SCRIPT, 2 HOLD)" % mode
        if cmd == _MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if ps[0] != 1.0:
                return _MAV_RESULT_UNSUPPORTED, "only param1=1 (reboot) is supported"
            if self.armed:
                return _MAV_RESULT_DENIED, "reboot denied: disarm first"
            return _MAV_RESULT_ACCEPTED, "rebooting"
        return _MAV_RESULT_UNSUPPORTED, None

    def start_script(self, value, now):
        if value != int(value) or value < 1 or value > 4294967295:
            return _MAV_RESULT_DENIED, "script start: bad script id %g" % value
        sid = int(value)
        if not self.armed:
            return _MAV_RESULT_DENIED, "script start denied: not armed"
        if self.failsafe.gcs_lost:
            return _MAV_RESULT_DENIED, "script start denied: GCS failsafe active"
        if now - self.est.fix_t > self.params.get("FS_POSE_TIMEOUT"):
            return _MAV_RESULT_DENIED, "script start denied: no recent pose feedback"
        ok, dup, reason = self.executor.start(sid, now)
        if not ok:
            return _MAV_RESULT_DENIED, "script start denied: " + reason
        if dup:
            return _MAV_RESULT_ACCEPTED, None
        self.mode = _TAILBOT_MODE_SCRIPT
        return _MAV_RESULT_ACCEPTED, "script %d started" % sid

    # ---- the tick -----------------------------------------------------------------------
    def tick(self):
        t0 = _ticks_us()
        hal = self.hal
        self.now_us = hal.clock.now_us()
        if self.t_boot is None:
            self.t_boot = self.now_us
        now = (self.now_us - self.t_boot) * 1e-6
        self.now = now
        if self.last_t is None:
            dt = self.tick_us * 1e-6
        else:
            dt = now - self.last_t
        self.last_t = now
        # 1. sensors
        odo = hal.odo.distance()
        self.est.update(now, odo, hal.odo.yaw_rate())
        self.hall = hal.hall.state()
        # 2. link (rx: commands, params, missions, pose fixes)
        self.link.poll(now)
        if self._pending_fault is not None:
            self.fault(self._pending_fault[0], self._pending_fault[1])
            self._pending_fault = None
        # 3. executor
        ex = self.executor
        ex.step(now, odo, self.hall)
        # 4. controller
        p = self.params
        self.out.command(ex.cmd_speed, ex.cmd_steer, dt, p.get("SPD_MAX"), p.get("SPD_ACCEL"),
                         p.get("STEER_MAX"), p.get("STEER_RATE"))
        # 5. failsafe
        if not self.failsafe.check(now):
            self.out.stop()
        # actuators
        hal.drive.set(self.out.speed)
        hal.steer.set(self.out.steer)
        hal.hook.set(ex.cmd_hook)
        if self.estop or self.mode == _TAILBOT_MODE_FAILSAFE:
            hal.led.set(LED_FAILSAFE)
        elif ex.state == RUNNING:
            hal.led.set(LED_RUNNING)
        elif self.armed:
            hal.led.set(LED_ARMED)
        else:
            hal.led.set(LED_IDLE)
        # telemetry
        self.link.service(now)
        hal.wdt.feed()
        self.ticks += 1
        used = _ticks_diff(_ticks_us(), t0)
        self.load_permille = min(1000, used * 1000 // self.tick_us)

    def run(self):
        hal = self.hal
        _gc_early()
        if hasattr(hal, "hello"):
            hal.hello(self.sysid, self.tick_us)
        while True:
            if not hal.begin_tick(self.tick_us):
                break
            self.tick()
            if self.reboot_pending:
                hal.drive.stop()
                hal.reboot()
            hal.end_tick()
            if self.reboot_pending:
                break
        hal.drive.stop()

# Failsafes, checked every tick after the controller: GCS heartbeat loss, pose feedback loss
# while running, geofence, disarm / emergency stop. Any trip stops the motors at once.
# Geofence as ArduPilot's: a breach fails the script (FENCE, not INTERNAL); a script started while
# outside is the ground station's recovery and may run as long as it does not go further out
# (the car may only come back; once inside the fence holds in full again). The 0.15 m a recovery may
# go beyond where it started: the stop from 0.4 m/s at SPD_ACCEL 3 (0.03 m) plus a late pose fix's
# jump of the estimate (0.09 m measured on the lab path under load); the walls lie 0.37 m further.
# dialect constants (protocol/tailbot.xml; tests/firmware/test_fw_budget.py checks them)
try:
    from micropython import const
except ImportError:  # CPython (hil/inproc.py, tests)
    def const(x):
        return x

_MAV_SEVERITY_CRITICAL = const(2)
_MAV_SEVERITY_NOTICE = const(5)
_TAILBOT_FAULT_FENCE = const(12)
_TAILBOT_FAULT_LINK_LOST = const(2)
_TAILBOT_FAULT_POSE_LOST = const(3)
_TAILBOT_MODE_FAILSAFE = const(3)
_TAILBOT_MODE_IDLE = const(0)
_TAILBOT_MODE_SCRIPT = const(1)


class Failsafe:
    def __init__(self, app):
        self.app = app
        self.gcs_lost = False
        self.fence_sid = -1       # script the fence reference belongs to
        self.fence_ref = 0.0      # m outside allowed (a recovery script started outside; only shrinks)
        self.fence_out = 0.0      # m outside at the last breach (until the car is seen inside again)

    def check(self, now):
        """Returns True when motion is allowed this tick."""
        app = self.app
        p = app.params
        ex = app.executor
        gcs_age = now - app.last_gcs
        if gcs_age > p.get("FS_GCS_TIMEOUT"):
            if not self.gcs_lost and (app.armed or ex.state == 2):
                self.gcs_lost = True
                app.event(_MAV_SEVERITY_CRITICAL, "failsafe: no GCS heartbeat for %.2f s, stopping" % gcs_age)
                app.mode = _TAILBOT_MODE_FAILSAFE
                ex.abort(4, _TAILBOT_FAULT_LINK_LOST)
        elif self.gcs_lost:
            self.gcs_lost = False
            if app.mode == _TAILBOT_MODE_FAILSAFE:
                app.mode = _TAILBOT_MODE_IDLE
            app.event(_MAV_SEVERITY_NOTICE, "GCS heartbeat regained")
        if ex.state == 2:
            age = now - app.est.fix_t
            if age > p.get("FS_POSE_TIMEOUT"):
                app.event(_MAV_SEVERITY_CRITICAL, "failsafe: no pose feedback for %.2f s, stopping" % age)
                ex.abort(4, _TAILBOT_FAULT_POSE_LOST)
            elif p.get("FENCE_ENABLE") and app.est.valid:
                est = app.est
                out = max(abs(est.x) - p.get("FENCE_X"), abs(est.y) - p.get("FENCE_Y"))
                sid = ex.script_id()
                if sid != self.fence_sid:
                    # a script started outside (now, or at the last breach: a late fix may have moved the
                    # estimate since) is a recovery: it may run while it does not go further out
                    self.fence_sid = sid
                    ref = self.fence_out if self.fence_out > out else out
                    self.fence_ref = ref if ref > 0.0 else 0.0
                elif 0.0 < out < self.fence_ref:
                    self.fence_ref = out
                if out <= 0.0:
                    self.fence_out = 0.0
                elif out > (self.fence_ref + 0.15 if self.fence_ref > 0.0 else 0.0):
                    self.fence_out = out
                    app.event(_MAV_SEVERITY_CRITICAL, "failsafe: geofence breach at (%.2f, %.2f)" % (est.x, est.y))
                    ex.abort(4, _TAILBOT_FAULT_FENCE)
        if ex.state != 2 and app.mode == _TAILBOT_MODE_SCRIPT:
            app.mode = _TAILBOT_MODE_IDLE
        return app.armed and not app.estop and not self.gcs_lost and ex.state == 2

# Failsafes, checked every tick after the controller: GCS heartbeat loss, pose feedback loss
# while running, geofence, disarm / emergency stop. Any trip stops the motors at once.
from protocol import messages as M


class Failsafe:
    def __init__(self, app):
        self.app = app
        self.gcs_lost = False

    def check(self, now):
        """Returns True when motion is allowed this tick."""
        app = self.app
        p = app.params
        ex = app.executor
        gcs_age = now - app.last_gcs
        if gcs_age > p.get("FS_GCS_TIMEOUT"):
            if not self.gcs_lost and (app.armed or ex.state == 2):
                self.gcs_lost = True
                app.event(M.MAV_SEVERITY_CRITICAL, "failsafe: no GCS heartbeat for %.2f s, stopping" % gcs_age)
                app.mode = M.TAILBOT_MODE_FAILSAFE
                ex.abort(4, M.TAILBOT_FAULT_LINK_LOST)
        elif self.gcs_lost:
            self.gcs_lost = False
            if app.mode == M.TAILBOT_MODE_FAILSAFE:
                app.mode = M.TAILBOT_MODE_IDLE
            app.event(M.MAV_SEVERITY_NOTICE, "GCS heartbeat regained")
        if ex.state == 2:
            age = now - app.est.fix_t
            if age > p.get("FS_POSE_TIMEOUT"):
                app.event(M.MAV_SEVERITY_CRITICAL, "failsafe: no pose feedback for %.2f s, stopping" % age)
                ex.abort(4, M.TAILBOT_FAULT_POSE_LOST)
            elif p.get("FENCE_ENABLE") and app.est.valid:
                est = app.est
                fx = p.get("FENCE_X")
                fy = p.get("FENCE_Y")
                if est.x > fx or est.x < -fx or est.y > fy or est.y < -fy:
                    app.event(M.MAV_SEVERITY_CRITICAL, "failsafe: geofence breach at (%.2f, %.2f)" % (est.x, est.y))
                    ex.abort(4, M.TAILBOT_FAULT_INTERNAL)
        if ex.state != 2 and app.mode == M.TAILBOT_MODE_SCRIPT:
            app.mode = M.TAILBOT_MODE_IDLE
        return app.armed and not app.estop and not self.gcs_lost and ex.state == 2

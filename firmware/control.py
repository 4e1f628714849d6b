# Pose estimation (dead reckoning fused with pose fixes) and path tracking (pure pursuit for a
# kinematic bicycle), plus actuator shaping (limits and slew rates). MicroPython-compatible;
# the per-tick methods keep state in attributes and build no containers.
import math

TWO_PI = 6.283185307179586


def wrap(a):
    """Angle to (-pi, pi]."""
    while a > math.pi:
        a -= TWO_PI
    while a <= -math.pi:
        a += TWO_PI
    return a


def clamp(v, lo, hi):
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


class Estimator:
    """Own pose: integrates odometry distance and gyro yaw rate between pose fixes."""

    def __init__(self):
        self.x = 0.0
        self.y = 0.0
        self.theta = 0.0
        self.v = 0.0
        self.omega = 0.0
        self.valid = False
        self.fix_t = -1.0e9   # time of the last fix (s, firmware clock)
        self.last_odo = None
        self.last_t = None

    def update(self, t, odo, gyro):
        if self.last_odo is None:
            self.last_odo = odo
            self.last_t = t
            return
        ds = odo - self.last_odo
        dt = t - self.last_t
        self.last_odo = odo
        self.last_t = t
        dth = gyro * dt
        mid = self.theta + 0.5 * dth
        self.x += ds * math.cos(mid)
        self.y += ds * math.sin(mid)
        self.theta = wrap(self.theta + dth)
        self.omega = gyro
        if dt > 0.0:
            self.v += 0.5 * (ds / dt - self.v)

    def fix(self, t, x, y, theta, blend, lag=0.0):
        """Pose feedback from the ground station (tracker), taken `lag` s ago (POSE_LAG).

        A fix is old by the time it arrives (camera + tracking + radio); at strike speed 30 ms is
        4.5 cm. It is moved forward by what the car did since (own speed and yaw rate)."""
        if lag > 0.0:
            dth = self.omega * lag
            d = self.v * lag
            x += d * math.cos(theta + 0.5 * dth)
            y += d * math.sin(theta + 0.5 * dth)
            theta += dth
        if not self.valid or blend >= 1.0:
            self.x = x
            self.y = y
            self.theta = wrap(theta)
        else:
            self.x += blend * (x - self.x)
            self.y += blend * (y - self.y)
            self.theta = wrap(self.theta + blend * wrap(theta - self.theta))
        self.valid = True
        self.fix_t = t


class Track:
    """External entity pose (target object or partner car) from TAILBOT_POSE feedback."""

    def __init__(self):
        self.x = 0.0
        self.y = 0.0
        self.theta = 0.0
        self.vx = 0.0
        self.vy = 0.0
        self.flags = 0
        self.t = -1.0e9

    def set(self, t, x, y, theta, vx, vy, flags):
        self.x = x
        self.y = y
        self.theta = theta
        self.vx = vx
        self.vy = vy
        self.flags = flags
        self.t = t

    def fresh(self, now, timeout):
        return (self.flags & 1) and (now - self.t) <= timeout


def pursue_point(est, px, py, reverse):
    """Curvature (1/m, + left) that brings the car's reference point onto (px, py)."""
    dx = px - est.x
    dy = py - est.y
    d2 = dx * dx + dy * dy
    if d2 < 1e-8:
        return 0.0
    heading = est.theta
    if reverse:
        heading += math.pi
    alpha = math.atan2(dy, dx) - heading
    sa = math.sin(alpha)
    if math.cos(alpha) < 0.0:
        # the point lies behind: 2 sin(alpha) / Ld shrinks to 0 as it comes right behind, and the car drove
        # straight AWAY from it (a tow LINE begun facing away from the goal after a long wind ran 1 m into
        # the fence); turn as hard as towards a point abeam, on the point's side, until it is ahead
        sa = -1.0 if sa < 0.0 else 1.0
    # 2 sin(alpha) / Ld, with Ld = distance to the goal point
    return 2.0 * sa / math.sqrt(d2)


def line_progress(est, ax, ay, ux, uy):
    """Along-track distance of the car from A along the unit vector u."""
    return (est.x - ax) * ux + (est.y - ay) * uy


def circle_angle(est, cx, cy):
    return math.atan2(est.y - cy, est.x - cx)


class Output:
    """Turns (speed, curvature or steering angle) into limited, slew-rate-limited actuator values."""

    def __init__(self):
        self.speed = 0.0
        self.steer = 0.0

    def reset(self):
        self.speed = 0.0
        self.steer = 0.0

    def command(self, speed, steer, dt, spd_max, accel, steer_max, steer_rate):
        if speed != speed:   # NaN guard: never pass a NaN to the motors
            speed = 0.0
        if steer != steer:
            steer = 0.0
        speed = clamp(speed, -spd_max, spd_max)
        steer = clamp(steer, -steer_max, steer_max)
        ds = accel * dt
        self.speed = clamp(speed, self.speed - ds, self.speed + ds)
        dd = steer_rate * dt
        self.steer = clamp(steer, self.steer - dd, self.steer + dd)

    def stop(self):
        """Immediate stop (failsafe): no slew on the way down."""
        self.speed = 0.0


def steer_for_curvature(k, wheelbase, reverse):
    a = math.atan(wheelbase * k)
    if reverse:
        return -a
    return a

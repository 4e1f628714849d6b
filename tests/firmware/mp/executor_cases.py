# Executor segment logic on a fake HAL under real MicroPython.
# usage: micropython executor_cases.py ROOT TMPDIR [test_name ...]
import math
import sys

ROOT = sys.argv[1]
TMP = sys.argv[2]
sys.path.insert(0, ROOT + "/tests/firmware/mp")
import fakehal  # noqa: E402

fakehal.setup(ROOT)
from fakehal import check  # noqa: E402

from protocol import messages as M  # noqa: E402
from protocol.script import Script, Segment  # noqa: E402

_n = [0]


def new_app(x=0.0, y=0.0, th=0.0, sysid=1, data=None):
    from app import App

    if data is None:
        _n[0] += 1
        data = TMP + "/app%d" % _n[0]
    h = fakehal.make_hal(data, x, y, th)
    a = App(h, sysid)
    g = fakehal.Ground(a, h)
    return a, h, g, data


def start(a, g, script):
    g.run(0.1)
    why = a.executor.load(script)
    check(why is None, "load: %s" % why)
    r, why = a.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0, 0, 0, 0, 0, 0), a.now)
    check(r == 0, "arm: %s" % why)
    r, why = a.start_script(script.script_id, a.now)
    check(r == 0, "start: %s" % why)


def done(a):
    return lambda: a.executor.state != M.TAILBOT_SCRIPT_RUNNING


def near(v, want, tol, what):
    check(abs(v - want) <= tol, "%s = %.4f, want %.4f +- %.3f" % (what, v, want, tol))


def test_line_to_point_with_progress():
    a, h, g, _ = new_app()
    start(a, g, Script(11, [Segment("LINE", 0.4, 0, 10.0, 0.0, 1.0, 0.0), Segment("HOLD", 0.0, 6, 0.3)]))
    check(g.run(8.0, done(a)), "script did not finish")
    check(a.executor.state == M.TAILBOT_SCRIPT_DONE, "state %d" % a.executor.state)
    near(h.car.x, 1.0, 0.06, "x")
    near(h.car.y, 0.0, 0.02, "y")
    st = g.take("TAILBOT_SCRIPT_STATUS")
    prog = [m.fields["progress"] for m in st if m.fields["segment"] == 1 and m.fields["state"] == 2]
    check(len(prog) >= 5, "too few progress reports: %d" % len(prog))
    check(prog == sorted(prog) and prog[-1] > 0.8, "progress not increasing to ~1: %r" % prog)
    check(st[-1].fields["state"] == M.TAILBOT_SCRIPT_DONE, "last status %r" % st[-1].fields)
    check(h.drive.speed == 0.0, "not stopped at the end")


def test_line_converges_from_heading_error():
    a, h, g, _ = new_app(th=0.35)
    start(a, g, Script(12, [Segment("LINE", 0.4, 0, 10.0, 0.0, 1.5, 0.0)]))
    check(g.run(8.0, done(a)), "not finished")
    near(h.car.y, 0.0, 0.04, "y")
    near(h.car.th, 0.0, 0.15, "theta")


def test_line_to_a_point_behind_turns_round_to_it():
    # a tow LINE begun facing away from its goal (after a long wind): pure pursuit's 2 sin(alpha) / Ld
    # vanished for a point right behind and the car drove away from it until it timed out
    a, h, g, _ = new_app(th=3.1)
    start(a, g, Script(14, [Segment("LINE", 0.3, 0, 20.0, 0.0, 1.5, 0.0)]))
    far = [0.0]

    def watch():
        far[0] = max(far[0], -h.car.x)
        return a.executor.state != M.TAILBOT_SCRIPT_RUNNING

    check(g.run(15.0, watch), "not finished")
    check(a.executor.state == M.TAILBOT_SCRIPT_DONE, "state %d" % a.executor.state)
    near(h.car.x, 1.5, 0.15, "x")
    check(far[0] < 0.5, "drove %.2f m away from the point before turning" % far[0])


def test_reverse_line():
    a, h, g, _ = new_app()
    start(a, g, Script(13, [Segment("LINE", -0.3, 0, 10.0, 0.0, -0.6, 0.0)]))
    check(g.run(8.0, done(a)), "not finished")
    check(a.executor.state == M.TAILBOT_SCRIPT_DONE, "state")
    near(h.car.x, -0.6, 0.05, "x")
    near(h.car.th, 0.0, 0.1, "theta (reversing keeps heading)")


def test_arc_quarter_turn():
    a, h, g, _ = new_app()
    start(a, g, Script(14, [Segment("ARC", 0.4, 0, 10.0, math.pi / 2, 0.0, 0.5)]))
    check(g.run(8.0, done(a)), "not finished")
    near(h.car.x, 0.5, 0.08, "x")
    near(h.car.y, 0.5, 0.08, "y")
    near(h.car.th, math.pi / 2, 0.2, "theta")


def _ends_as_motion_model(seg, sid, tol_xy=0.08, tol_th=0.2, lock_radius=0.233, x=0.0, y=0.0, th=0.0):
    """Run one segment through the executor and check the car ends where protocol.motion says."""
    from protocol import motion

    a, h, g, _ = new_app(x, y, th)
    start(a, g, Script(sid, [seg]))
    check(g.run(12.0, done(a)), "not finished")
    check(a.executor.state == M.TAILBOT_SCRIPT_DONE, "state %d (reason %d)" % (a.executor.state, a.executor.reason))
    ex, ey, eth = motion.end_pose(seg, x, y, th, lock_radius)
    near(h.car.x, ex, tol_xy, "x")
    near(h.car.y, ey, tol_xy, "y")
    near(motion.wrap(h.car.th - eth), 0.0, tol_th, "theta - motion model")
    return h


def test_reversing_arc_ends_where_the_motion_model_says():
    # reversing round a centre on the car's right: + sweep, heading turns CCW (as does its bearing)
    _ends_as_motion_model(Segment("ARC", -0.3, 0, 12.0, math.pi / 2, 0.0, -0.5), 41)
    # centre on the left: what the compiler emits for a reversing Move("arc", sweep=+pi/2) (arg -pi/2)
    h = _ends_as_motion_model(Segment("ARC", -0.3, 0, 12.0, -math.pi / 2, 0.0, 0.5), 42)
    near(h.car.x, -0.5, 0.08, "x (behind the start)")


def test_reversing_wind_and_strike_end_where_the_motion_model_says():
    _ends_as_motion_model(Segment("WIND", -0.3, 0, 20.0, -0.5, 0.0, 0.4, 0.4), 43)
    a, _, _, _ = new_app()
    lock = 0.16 / math.tan(a.params.get("STEER_MAX"))      # fakehal's wheelbase
    _ends_as_motion_model(Segment("STRIKE", -0.3, 0, 12.0, math.pi / 2), 44, 0.1, 0.3, lock)


def test_strike_at_steering_lock():
    a, h, g, _ = new_app()
    start(a, g, Script(15, [Segment("STRIKE", 0.0, 0, 10.0, -math.pi, 0.0, 0.0)]))
    lock = a.params.get("STEER_MAX")
    seen = []
    for _ in range(300):
        g.tick()
        seen.append(h.steer.angle)
        if a.executor.state != M.TAILBOT_SCRIPT_RUNNING:
            break
    check(a.executor.state == M.TAILBOT_SCRIPT_DONE, "strike did not finish")
    near(min(seen), -lock, 1e-6, "steer at lock (CW)")
    near(abs(h.car.th), math.pi, 0.35, "heading after a half-turn strike")
    check(max(abs(v) for v in [h.car.v]) >= 0.0, "")


def test_wind_until_hooked():
    a, h, g, _ = new_app()
    start(a, g, Script(16, [Segment("WIND", 0.4, 4, 20.0, 3.0, 0.0, 0.3, 0.3)]))
    g.run(2.0)
    check(a.executor.state == M.TAILBOT_SCRIPT_RUNNING, "ended before hooked")
    d = math.sqrt(h.car.x ** 2 + (h.car.y - 0.3) ** 2)
    near(d, 0.3, 0.06, "winding radius")
    h.hall.value = 1
    g.run(0.02)
    check(a.executor.state == M.TAILBOT_SCRIPT_RUNNING, "hall end condition not debounced")
    g.run(0.05)
    check(a.executor.state == M.TAILBOT_SCRIPT_DONE, "hooked did not end the segment")


def test_wind_turns_complete():
    a, h, g, _ = new_app()
    start(a, g, Script(17, [Segment("WIND", 0.4, 0, 20.0, -1.0, 0.0, -0.3, 0.3)]))
    check(g.run(10.0, done(a)), "one CW turn did not finish")
    check(a.executor.state == M.TAILBOT_SCRIPT_DONE, "state")
    near(h.car.x, 0.0, 0.1, "back at start x")
    near(h.car.y, 0.0, 0.1, "back at start y")


def test_timeout_fails_script_and_stops():
    a, h, g, _ = new_app()
    start(a, g, Script(18, [Segment("LINE", 0.3, 2, 0.5, 0.0, 1.5, 0.0)]))
    check(g.run(2.0, done(a)), "timeout did not end the script")
    check(a.executor.state == M.TAILBOT_SCRIPT_FAILED, "state %d" % a.executor.state)
    check(a.executor.reason == M.TAILBOT_FAULT_TIMEOUT, "reason %d" % a.executor.reason)
    near(a.now, 0.1 + 0.5, 0.03, "failure time")
    check(h.drive.speed == 0.0, "motor not stopped")
    g.run(0.05)
    faults = g.take("TAILBOT_FAULT")
    check(faults and faults[-1].fields["code"] == M.TAILBOT_FAULT_TIMEOUT, "no TAILBOT_FAULT sent")


def test_object_stopped_after_min_distance():
    a, h, g, _ = new_app()
    g.obj = (0.6, 0.0, 1)
    start(a, g, Script(19, [Segment("LINE", 0.4, 1, 10.0, 0.3, 2.0, 0.0)]))
    g.obj = (0.6, 0.0, 3)  # stopped from the start: must not end before 0.3 m
    g.run(0.5)
    check(a.executor.state == M.TAILBOT_SCRIPT_RUNNING, "ended before the minimum distance")
    check(g.run(3.0, done(a)), "object stopped did not end the segment")
    check(a.executor.state == M.TAILBOT_SCRIPT_DONE, "state")
    near(a.executor.distance, 0.3, 0.03, "segment distance at the stop")


def test_strike_until_object_stopped_keeps_circling_past_sweep():
    a, h, g, _ = new_app()
    g.obj = (0.3, 0.3, 1)      # moving
    start(a, g, Script(28, [Segment("STRIKE", 1.5, 1, 10.0, 0.5, 0.0, 0.0), Segment("HOLD", 0.0, 6, 0.2)]))
    g.run(1.0)
    check(a.executor.state == M.TAILBOT_SCRIPT_RUNNING and a.executor.index == 0, "strike ended while the object moved")
    check(a.executor.progress == 1.0, "sweep should be complete (progress capped at 1)")
    check(h.drive.speed > 1.0, "strike not at strike speed")
    g.obj = (0.3, 0.3, 3)      # stopped
    g.run(0.05)
    check(a.executor.index == 1, "object stopped did not end the strike")
    g.obj = None


def test_dock_and_pair_kinds_are_refused_at_load():
    # DOCK (circling the anchor) and PAIR (holding behind a leader) do not match the physics; the
    # ground station docks with LINE/ARC segments ending DOCKED and a HOLD, so the car refuses them
    a, h, g, _ = new_app()
    for sid, seg in ((20, Segment("DOCK", 0.0, 2, 10.0, 0.0, 0.0, 0.0, 2.0)),
                     (21, Segment("PAIR", 0.5, 0, 20.0, 1.0, 1.5, 0.0, 0.4))):
        why = a.executor.load(Script(sid, [Segment("HOLD", 0.0, 6, 0.5), seg], role=2))
        check(why is not None and "segment 2" in why and "not run by this firmware" in why, "accepted: %r" % why)
        check(a.executor.state == 0, "a refused script was loaded")


def test_split_drive_and_hold():
    a, h, g, _ = new_app(th=math.pi / 2)
    start(a, g, Script(22, [Segment("SPLIT", 0.3, 0, 10.0, 1.0, 0.0, 0.0, 0.4)]))
    check(g.run(5.0, done(a)), "split drive did not finish")
    near(h.car.y, 0.4, 0.05, "split distance along heading")
    b, hb, gb, _ = new_app(sysid=2)
    hb.hall.value = 2
    start(b, gb, Script(23, [Segment("SPLIT", 0.0, 3, 10.0, 0.0, 0.0, 0.0, 0.0)]))
    gb.run(0.5)
    check(b.executor.state == M.TAILBOT_SCRIPT_RUNNING and hb.drive.speed == 0.0, "hold role moved/ended")
    p1 = b.executor.progress
    gb.run(0.5)
    check(0.0 < p1 < b.executor.progress < 1.0, "hold reports no progress (%r, %r): looks stalled"
          % (p1, b.executor.progress))
    hb.hall.value = 0
    gb.run(0.1)
    check(b.executor.state == M.TAILBOT_SCRIPT_DONE, "undocked did not end the split")


def test_split_reverse_until_undocked():
    # the ground station's split: the driving car backs straight up until its hall sensor reads free
    a, h, g, _ = new_app(th=0.0)
    h.hall.value = 2
    start(a, g, Script(24, [Segment("SPLIT", -0.3, 3, 10.0, 1.0, 0.0, 0.0, 1.6)]))
    g.run(1.0)
    check(a.executor.state == M.TAILBOT_SCRIPT_RUNNING and h.car.x < -0.1, "split did not reverse (x %.3f)" % h.car.x)
    h.hall.value = 0
    g.run(0.2)
    check(a.executor.state == M.TAILBOT_SCRIPT_DONE, "undocked did not end the reversing split")


def test_hook_arm_and_hold_time():
    a, h, g, _ = new_app()
    start(a, g, Script(25, [Segment("HOOK", 1.0, 0, 2.0), Segment("HOLD", 0.0, 6, 0.5), Segment("HOOK", 0.0, 0, 2.0)]))
    g.run(0.25)
    check(h.hook.on == 1, "hook not armed")
    check(g.run(2.0, done(a)), "hook/hold did not finish")
    check(h.hook.on == 0, "hook not released")
    near(a.now, 0.1 + 0.2 + 0.5 + 0.2, 0.05, "hook+hold+hook duration")


def test_exactly_once_across_retransmit_and_reboot():
    a, h, g, data = new_app()
    scr = Script(26, [Segment("HOLD", 0.0, 6, 0.2)])
    start(a, g, scr)
    r, why = a.start_script(26, a.now)
    check(r == 0, "retransmitted start must be acknowledged: %s" % why)
    g.run(1.0)
    check(a.executor.state == M.TAILBOT_SCRIPT_DONE, "state")
    check(a.journal.runs[26] == 1, "runs %r" % a.journal.runs)
    # reboot on the same data dir
    b, hb, gb, _ = new_app(data=data)
    check(b.journal.boot == a.journal.boot + 1, "boot counter")
    check(b.executor.load(scr) is not None, "re-upload of an executed id accepted")
    gb.run(0.1)
    b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0, 0, 0, 0, 0, 0), b.now)
    r, why = b.start_script(26, b.now)
    check(r == M.MAV_RESULT_DENIED, "start of an executed id after reboot accepted")
    check(b.journal.runs[26] == 1, "runs after reboot %r" % b.journal.runs)


def test_reboot_mid_script_reports_interrupt():
    a, h, g, data = new_app()
    start(a, g, Script(27, [Segment("LINE", 0.3, 0, 10.0, 0.0, 1.0, 0.0)]))
    g.run(0.3)
    b, hb, gb, _ = new_app(data=data)   # power cycle while running
    hb.quiet = True
    gb.run(0.2)
    texts = [m.fields["text"] for m in gb.take("STATUSTEXT")]
    check([t for t in texts if b"interrupted" in t], "no 'interrupted' statustext: %r" % texts)
    faults = gb.take("TAILBOT_FAULT")
    check(faults and faults[0].fields["code"] == M.TAILBOT_FAULT_REBOOT and faults[0].fields["detail"] == 27,
          "no REBOOT fault")
    check(hb.drive.speed == 0.0 and b.executor.state != M.TAILBOT_SCRIPT_RUNNING, "moving after reboot")


fakehal.run_cases(globals(), sys.argv[3:])

# Parameters, failsafes and the MAVLink command/mission paths on a fake HAL under real MicroPython.
# usage: micropython link_cases.py ROOT TMPDIR [test_name ...]
import sys

ROOT = sys.argv[1]
TMP = sys.argv[2]
sys.path.insert(0, ROOT + "/tests/firmware/mp")
import fakehal  # noqa: E402

fakehal.setup(ROOT)
from fakehal import check  # noqa: E402

from protocol import messages as M  # noqa: E402
from protocol import script as S  # noqa: E402

_n = [0]


def new_app(x=0.0, y=0.0, th=0.0, sysid=1, data=None):
    from app import App

    if data is None:
        _n[0] += 1
        data = TMP + "/link%d" % _n[0]
    h = fakehal.make_hal(data, x, y, th)
    a = App(h, sysid)
    g = fakehal.Ground(a, h)
    return a, h, g, data


def texts(g):
    return [m.fields["text"].decode() for m in g.take("STATUSTEXT")]


def acks(g):
    return [(m.fields["command"], m.fields["result"]) for m in g.take("COMMAND_ACK")]


def upload(g, script):
    items = script if isinstance(script, list) else S.to_mission_items(script, 1, 1)
    g.send("MISSION_COUNT", target_system=1, target_component=1, count=len(items), mission_type=0)
    for _ in range(200):
        g.tick()
        for r in g.take("MISSION_REQUEST_INT"):
            it = items[r.fields["seq"]]
            g.send("MISSION_ITEM_INT", **it)
        res = g.take("MISSION_ACK")
        if res:
            return res[-1].fields["type"]
    return None


def arm_start(a, g, sid):
    g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    g.run(0.05)
    g.command(M.TAILBOT_CMD_SCRIPT_START, float(sid))
    g.run(0.05)
    return acks(g)


def test_params_persist_across_restart():
    a, h, g, data = new_app(sysid=7)
    g.run(0.05)
    g.send("PARAM_SET", target_system=7, target_component=1, param_id="SPD_DRAG", param_value=0.55, param_type=9)
    g.send("PARAM_SET", target_system=7, target_component=1, param_id="FS_GCS_TIMEOUT", param_value=99.0, param_type=9)
    g.send("PARAM_SET", target_system=7, target_component=1, param_id="STEER_MAX", param_value=float("nan"),
           param_type=9)
    g.run(0.05)
    vals = dict((m.fields["param_id"], m.fields["param_value"]) for m in g.take("PARAM_VALUE"))
    check(abs(vals[b"SPD_DRAG"] - 0.55) < 1e-6, "PARAM_VALUE echo %r" % vals)
    check(vals[b"FS_GCS_TIMEOUT"] == 1.0, "out-of-range PARAM_SET changed the value")
    check(abs(vals[b"STEER_MAX"] - 0.45) < 1e-6, "NaN PARAM_SET changed the value")
    t = texts(g)
    check([x for x in t if "FS_GCS_TIMEOUT" in x and "range" in x], "no reason for the rejected set: %r" % t)
    b, hb, gb, _ = new_app(data=data, sysid=None)
    check(b.sysid == 7, "sysid not persisted")
    check(abs(b.params.get("SPD_DRAG") - 0.55) < 1e-6, "SPD_DRAG not persisted: %r" % b.params.get("SPD_DRAG"))
    check(b.params.get("FS_GCS_TIMEOUT") == 1.0, "bad value persisted")
    # a corrupt / hand-edited file: bad entries are ignored, the rest still loads
    hb.store.write_bytes("params.json", b'{"SPD_DRAG": 9999, "WHEELBASE": 0.2, "NOPE": 1}')
    c, _, _, _ = new_app(data=data, sysid=None)
    check(c.params.get("SPD_DRAG") == 0.4 and c.params.get("WHEELBASE") == 0.2, "tolerant load")
    hb.store.write_bytes("params.json", b"{garbage")
    d, _, _, _ = new_app(data=data, sysid=None)
    check(d.params.get("WHEELBASE") == 0.16, "corrupt file must fall back to defaults")


def test_param_list_and_read():
    a, h, g, _ = new_app()
    g.send("PARAM_REQUEST_LIST", target_system=1, target_component=1)
    g.run(0.5)
    pv = g.take("PARAM_VALUE")
    from params import TABLE

    check(len(pv) == len(TABLE), "got %d of %d params" % (len(pv), len(TABLE)))
    check(sorted(m.fields["param_index"] for m in pv) == list(range(len(TABLE))), "indices")
    check(all(m.fields["param_count"] == len(TABLE) for m in pv), "param_count")
    g.send("PARAM_REQUEST_READ", target_system=1, target_component=1, param_id="TAIL_LEN", param_index=-1)
    g.run(0.02)
    pv = g.take("PARAM_VALUE")
    check(len(pv) == 1 and abs(pv[0].fields["param_value"] - 0.7) < 1e-6, "read by name")


def _running(a, g):
    check(upload(g, S.Script(40, [S.Segment("LINE", 0.3, 0, 20.0, 0.0, 2.0, 0.0)])) == 0, "upload")
    r = arm_start(a, g, 40)
    check(r == [(400, 0), (31050, 0)], "arm/start acks %r" % r)
    check(a.executor.state == M.TAILBOT_SCRIPT_RUNNING, "not running")


def test_gcs_heartbeat_loss_stops_within_timeout():
    for timeout in (1.0, 0.4):
        a, h, g, _ = new_app()
        a.params.set("FS_GCS_TIMEOUT", timeout)
        g.hb_hz = 5.0
        _running(a, g)
        g.run(0.5)
        g.hb_hz = 0.0
        last_hb = (g.next_hb - 200000) * 1e-6      # the last heartbeat went out at this sim time
        moving_until = None
        stop_at = None
        for _ in range(300):
            g.tick()
            t = (h.clock.t - 10000) * 1e-6
            if h.drive.speed != 0.0:
                moving_until = t
            elif stop_at is None:
                stop_at = t
                break
        check(stop_at is not None, "never stopped")
        lag = stop_at - last_hb
        check(lag <= timeout + 0.011, "stopped %.3f s after the last heartbeat (timeout %.2f)" % (lag, timeout))
        check(lag >= timeout - 0.011, "stopped early: %.3f s (timeout %.2f, moving until %r)" % (lag, timeout, moving_until))
        check(a.executor.state == M.TAILBOT_SCRIPT_FAILED and a.executor.reason == M.TAILBOT_FAULT_LINK_LOST, "reason")
        check(a.mode == M.TAILBOT_MODE_FAILSAFE, "mode")
        g.run(1.05)
        check([x for x in texts(g) if "failsafe" in x], "no failsafe statustext")
        hb = g.take("HEARTBEAT")
        check(hb[-1].fields["custom_mode"] == M.TAILBOT_MODE_FAILSAFE, "heartbeat mode")
        g.hb_hz = 5.0
        g.run(0.3)
        check(a.mode == M.TAILBOT_MODE_IDLE and h.drive.speed == 0.0, "recovery must not resume motion")


def test_pose_loss_stops():
    a, h, g, _ = new_app()
    _running(a, g)
    g.run(0.3)
    g.pose_hz = 0.0
    t_last = (g.next_pose - 50000) * 1e-6
    for _ in range(200):
        g.tick()
        if h.drive.speed == 0.0:
            break
    lag = (h.clock.t - 10000) * 1e-6 - t_last
    check(h.drive.speed == 0.0 and lag <= a.params.get("FS_POSE_TIMEOUT") + 0.011, "pose loss lag %.3f" % lag)
    check(a.executor.reason == M.TAILBOT_FAULT_POSE_LOST, "reason %d" % a.executor.reason)


def test_non_finite_command_denied_no_motion():
    a, h, g, _ = new_app()
    check(upload(g, S.Script(41, [S.Segment("LINE", 0.3, 0, 20.0, 0.0, 1.0, 0.0)])) == 0, "upload")
    g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, float("nan"))
    g.run(0.05)
    check(acks(g) == [(400, M.MAV_RESULT_DENIED)], "NaN arm not denied")
    check(not a.armed, "armed by a NaN command")
    g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    g.command(M.TAILBOT_CMD_SCRIPT_START, 41.0, float("inf"))
    g.command(M.TAILBOT_CMD_SCRIPT_START, 41.5)
    g.run(0.5)
    check(acks(g) == [(400, 0), (31050, 2), (31050, 2)], "non-finite / bad id start not denied")
    t = texts(g)
    check([x for x in t if "not finite" in x], "no reason text: %r" % t)
    check(a.executor.state == M.TAILBOT_SCRIPT_LOADED and h.car.odo == 0.0 and h.drive.speed == 0.0, "moved")


def test_estop_and_disarm():
    a, h, g, _ = new_app()
    _running(a, g)
    g.run(0.3)
    check(h.drive.speed != 0.0, "not moving")
    g.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 1.0)
    g.tick()
    check(h.drive.speed == 0.0, "estop did not stop in the same tick")
    check(a.executor.reason == M.TAILBOT_FAULT_ESTOP and not a.armed, "estop state")
    g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0)
    g.run(0.05)
    check(acks(g)[-2:] == [(400, 2), (400, 0)], "estop latch / force clear")


def test_geofence_stops():
    a, h, g, _ = new_app(x=2.3)
    check(upload(g, S.Script(42, [S.Segment("LINE", 0.4, 0, 20.0, 0.0, 3.5, 0.0)])) == 0, "upload")
    arm_start(a, g, 42)
    g.run(3.0, lambda: a.executor.state != M.TAILBOT_SCRIPT_RUNNING)
    check(a.executor.state == M.TAILBOT_SCRIPT_FAILED, "fence did not stop the script")
    check(h.car.x < a.params.get("FENCE_X") + 0.05, "drove past the fence: x=%.3f" % h.car.x)
    check(a.executor.reason == M.TAILBOT_FAULT_FENCE, "breach reported as %d, not FENCE" % a.executor.reason)


def test_geofence_recovery_only_back_inside():
    # ArduPilot's fence recovery: outside the fence a new script may run only while it comes back
    a, h, g, _ = new_app(x=2.7, th=3.14159)
    check(upload(g, S.Script(44, [S.Segment("LINE", 0.3, 0, 20.0, 0.0, 2.2, 0.0)])) == 0, "upload in")
    arm_start(a, g, 44)
    g.run(4.0, lambda: a.executor.state != M.TAILBOT_SCRIPT_RUNNING)
    check(a.executor.state == M.TAILBOT_SCRIPT_DONE, "recovery script stopped: state %d reason %d"
          % (a.executor.state, a.executor.reason))
    check(h.car.x < a.params.get("FENCE_X"), "not back inside: x=%.3f" % h.car.x)
    b, hb, gb, _ = new_app(x=2.7, th=0.0)
    check(upload(gb, S.Script(45, [S.Segment("LINE", 0.3, 0, 20.0, 0.0, 3.5, 0.0)])) == 0, "upload out")
    arm_start(b, gb, 45)
    gb.run(3.0, lambda: b.executor.state != M.TAILBOT_SCRIPT_RUNNING)
    check(b.executor.state == M.TAILBOT_SCRIPT_FAILED and b.executor.reason == M.TAILBOT_FAULT_FENCE,
          "a script going further out was not stopped")
    check(hb.car.x < 2.7 + 0.15 + 0.05, "went further out: x=%.3f" % hb.car.x)   # the 0.15 m allowance + the stop
    # the recovery right after a breach: allowed as far out as the breach was, even if the estimate
    # at its start reads inside; it ends inside
    c, hc, gc_, _ = new_app(x=2.3, th=0.0)
    check(upload(gc_, S.Script(46, [S.Segment("LINE", 0.4, 0, 20.0, 0.0, 3.5, 0.0)])) == 0, "upload breach")
    arm_start(c, gc_, 46)
    gc_.run(3.0, lambda: c.executor.state != M.TAILBOT_SCRIPT_RUNNING)
    check(c.executor.reason == M.TAILBOT_FAULT_FENCE and c.failsafe.fence_out > 0.0, "no breach recorded")
    c.failsafe.fence_out = 0.2                   # as if the breach had been found 0.2 m out
    check(upload(gc_, S.Script(47, [S.Segment("LINE", -0.3, 0, 20.0, 0.0, 2.0, 0.0)])) == 0, "upload back")
    gc_.command(M.TAILBOT_CMD_SCRIPT_START, 47.0)
    gc_.run(5.0, lambda: c.executor.state != M.TAILBOT_SCRIPT_RUNNING)
    check(c.executor.state == M.TAILBOT_SCRIPT_DONE, "recovery after a breach stopped: reason %d" % c.executor.reason)
    check(hc.car.x < c.params.get("FENCE_X") and c.failsafe.fence_out == 0.0, "not back inside: x=%.3f" % hc.car.x)


def test_mission_upload_download_and_reject():
    a, h, g, _ = new_app()
    scr = S.Script(43, [S.Segment("LINE", 0.3, 0, 20.0, 0.0, 1.0, 0.5), S.Segment("HOLD", 0.0, 6, 1.0)], target=5)
    check(upload(g, scr) == 0, "upload")
    g.send("MISSION_REQUEST_LIST", target_system=1, target_component=1, mission_type=0)
    g.run(0.02)
    cnt = g.take("MISSION_COUNT")
    check(cnt and cnt[0].fields["count"] == 3, "download count")
    items = []
    for i in range(3):
        g.send("MISSION_REQUEST_INT", target_system=1, target_component=1, seq=i, mission_type=0)
        g.run(0.02)
        items.extend(m.fields for m in g.take("MISSION_ITEM_INT"))
    check(S.from_mission_items(items) == scr, "downloaded script differs")
    bad = S.to_mission_items(scr, 1, 1)
    bad[1]["param3"] = -1.0     # timeout must be > 0
    g.send("MISSION_COUNT", target_system=1, target_component=1, count=3, mission_type=0)
    res = None
    for _ in range(50):
        g.tick()
        for r in g.take("MISSION_REQUEST_INT"):
            g.send("MISSION_ITEM_INT", **bad[r.fields["seq"]])
        m = g.take("MISSION_ACK")
        if m:
            res = m[-1].fields["type"]
            break
    check(res == M.MAV_MISSION_INVALID, "invalid script accepted: %r" % res)
    check(a.executor.script.script_id == 43, "a rejected upload replaced the loaded script")


def test_upload_out_of_memory_answers_no_space():
    """An upload that hits MemoryError (at MISSION_COUNT, on an item, or building the Script) is
    answered MAV_MISSION_NO_SPACE with a STATUSTEXT naming the memory, not left to time out; the
    loaded script stays, and the next upload works."""
    a, h, g, _ = new_app()
    scr = S.Script(44, [S.Segment("LINE", 0.3, 0, 20.0, 0.0, 1.0, 0.5), S.Segment("HOLD", 0.0, 6, 1.0)])
    check(upload(g, scr) == 0, "first upload")
    g.run(0.2)
    texts(g)

    def oom(*args, **kw):
        raise MemoryError("memory allocation failed, allocating 1024 bytes")

    nxt = S.to_mission_items(S.Script(45, [S.Segment("HOLD", 0.0, 6, 1.0)]), 1, 1)
    for name in ("Packed", "segment_of", "Script"):
        orig = getattr(S, name)
        setattr(S, name, oom)
        try:
            res = upload(g, nxt)
        finally:
            setattr(S, name, orig)
        g.run(0.2)
        t = texts(g)
        check(res == M.MAV_MISSION_NO_SPACE, "%s MemoryError: MISSION_ACK %r, want NO_SPACE" % (name, res))
        check([x for x in t if "out of memory" in x], "%s MemoryError: no STATUSTEXT about memory: %r" % (name, t))
        check(a.link.up is None, "%s MemoryError: the upload was not dropped" % name)
        check(a.executor.script.script_id == 44, "%s MemoryError replaced the loaded script" % name)
    # not even the answer fits at first: it goes out on a later tick
    orig_seg, orig_send = S.segment_of, a.link.send
    fails = [0]

    def send(name, **fields):
        if name == "MISSION_ACK" and fails[0] < 3:
            fails[0] += 1
            raise MemoryError("memory allocation failed, allocating 96 bytes")
        orig_send(name, **fields)

    S.segment_of = oom
    a.link.send = send
    try:
        res = upload(g, nxt)
    finally:
        S.segment_of = orig_seg
        a.link.send = orig_send
    check(res == M.MAV_MISSION_NO_SPACE and fails[0] == 3, "deferred NO_SPACE: %r after %d failures" % (res, fails[0]))
    check(a.link.oom[2] == -1, "the deferred answer is still pending")
    check(upload(g, S.Script(46, [S.Segment("HOLD", 0.0, 6, 1.0)])) == 0, "upload after MemoryErrors")
    check(a.executor.script.script_id == 46, "the upload after the MemoryErrors did not load")


def test_signing_rejects_unsigned():
    from protocol import codec

    a, h, g, data = new_app()
    key = bytes(range(32))
    h.store.write_bytes("signing.key", key)
    b, hb, gb, _ = new_app(data=data)
    check(b.link.signing is not None, "key file not picked up")
    gb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)   # unsigned
    gb.run(0.1)
    check(not acks(gb) and not b.armed, "unsigned command accepted with a key set")
    sig = codec.Signing(key, link_id=1)
    gb.gcs = codec.Packer(255, 190, sig)
    gb.parser = codec.Parser(codec.Signing(key, link_id=1))
    gb.msgs = []
    gb.run(0.1)
    gb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    gb.run(0.1)
    check(acks(gb) == [(400, 0)] and b.armed, "signed command rejected")
    check(gb.msgs and all(m.signed for m in gb.msgs), "telemetry must be signed")
    gb.send("PARAM_REQUEST_LIST", target_system=1, target_component=1)
    gb.run(0.5)
    for m in gb.take("PARAM_VALUE"):
        check(abs(m.fields["param_value"]) < 1e6, "suspicious param value")
    raw = bytes(hb.uart.tx)
    check(key not in raw, "key leaked")
    # replay across a reboot: a signed DISARM captured before it must be rejected after it
    captured = gb.gcs.pack("COMMAND_LONG", target_system=1, target_component=1, command=400, param1=0.0)
    hb.uart.rx.extend(captured)
    gb.run(0.1)
    check(not b.armed, "signed disarm not accepted")
    c, hc, gc_, _ = new_app(data=data)
    gc_.hb_hz = 0.0
    gc_.run(0.05)
    c.armed = True
    hc.uart.rx.extend(captured)
    gc_.run(0.1)
    check(c.armed, "a replayed pre-reboot frame was accepted")
    check(c.link.parser.stats["replay"] >= 1, "replay not counted: %r" % c.link.parser.stats)


def test_load_key_forms():
    """A raw 32-byte key is taken as is, whitespace edge bytes too (they were once stripped away,
    and the car ran unsigned); 64 hex digits with or without a newline; zeros and junk are no key."""
    import hal
    from link import KEY_FILE, load_key

    st = hal.Store(TMP + "/keys")
    raw = b"\n" + bytes(range(1, 31)) + b" "
    for data, want in ((raw, raw), (b"\x0b" * 32, b"\x0b" * 32),
                       (bytes(range(32)).hex().encode(), bytes(range(32))),
                       (bytes(range(32)).hex().encode() + b"\n", bytes(range(32))),
                       (bytes(32), None), (b"zz" * 32, None), (b"short", None)):
        st.write_bytes(KEY_FILE, data)
        got = load_key(st)
        check(got == want, "load_key(%r) -> %r, want %r" % (data[:8], got, want))


fakehal.run_cases(globals(), sys.argv[3:])

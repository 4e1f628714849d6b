# MAVLink 2 link over the HAL UART, through protocol.codec: telemetry (HEARTBEAT, SYS_STATUS,
# TAILBOT_*), commands (COMMAND_LONG -> COMMAND_ACK), the PARAM protocol, mission upload/download
# of motion scripts, pose feedback, STATUSTEXT events, optional signing (key file in the data dir,
# never transmitted).
try:
    from micropython import const
except ImportError:  # CPython (hil/inproc.py, tests)
    def const(x):
        return x

import math

# protocol.script at boot (main.py BOOT_IMPORTS), not at the first upload: loaded mid-run it needs
# contiguous blocks that the running firmware's fragmented heap no longer has
from protocol import codec
from protocol import script as S

# dialect constants (protocol/tailbot.xml; tests/firmware/test_fw_budget.py checks them)
_MAV_AUTOPILOT_GENERIC = const(0)
_MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = const(246)
_MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = const(520)
_MAV_CMD_REQUEST_MESSAGE = const(512)
_MAV_PROTOCOL_CAPABILITY_MAVLINK2 = const(8192)
_MAV_PROTOCOL_CAPABILITY_MISSION_INT = const(4)
_MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT = const(2)
_MAV_MISSION_ACCEPTED = const(0)
_MAV_MISSION_DENIED = const(14)
_MAV_MISSION_INVALID = const(5)
_MAV_MISSION_INVALID_SEQUENCE = const(13)
_MAV_MISSION_NO_SPACE = const(4)
_MAV_MISSION_TYPE_MISSION = const(0)
_MAV_MISSION_UNSUPPORTED = const(3)
_MAV_PARAM_TYPE_INT32 = const(6)
_MAV_PARAM_TYPE_REAL32 = const(9)
_MAV_RESULT_ACCEPTED = const(0)
_MAV_RESULT_DENIED = const(2)
_MAV_SEVERITY_DEBUG = const(7)
_MAV_SEVERITY_ERROR = const(3)
_MAV_SEVERITY_INFO = const(6)
_MAV_SEVERITY_NOTICE = const(5)
_MAV_SEVERITY_WARNING = const(4)
_MAV_TYPE_GCS = const(6)
_MAV_TYPE_GROUND_ROVER = const(10)

KEY_FILE = "signing.key"
COMPID = const(1)
MAX_ITEMS = 65              # header + 64 segments
MISSION_RETRY_S = 0.5
MISSION_RETRIES = 6
PARAMS_PER_TICK = 2
STATUSTEXT_QUEUE = 10
FORCE_ARM = 21196

_ID_HEARTBEAT = const(0)
_ID_TAILBOT_POSE = const(53000)
_ID_ATT_POS_MOCAP = const(138)
_ID_COMMAND_LONG = const(76)
_ID_PARAM_REQUEST_LIST = const(21)
_ID_PARAM_REQUEST_READ = const(20)
_ID_PARAM_SET = const(23)
_ID_MISSION_COUNT = const(44)
_ID_MISSION_ITEM_INT = const(73)
_ID_MISSION_REQUEST_LIST = const(43)
_ID_MISSION_REQUEST_INT = const(51)
_ID_MISSION_REQUEST = const(40)
_ID_MISSION_ACK = const(47)
_ID_MISSION_CLEAR_ALL = const(45)
_ID_SETUP_SIGNING = const(256)
_ID_TIMESYNC = const(111)
_ID_AUTOPILOT_VERSION = const(148)
_SAVE_TS_ON = (_ID_COMMAND_LONG, _ID_PARAM_SET, _ID_MISSION_COUNT, _ID_MISSION_ITEM_INT, _ID_MISSION_CLEAR_ALL, _ID_SETUP_SIGNING)
HEAP_SAMPLE_S = 1.0      # s between samples of the live heap (a gc.collect(): a few ms on a 128k board heap)
HEAP_REPORT_S = 10.0     # s between "heap" STATUSTEXTs (live now, peak since boot, free; bytes)
TS_FILE = "signing.ts"
TS_SAVE_S = 10.0         # s between saves of the signing timestamp (replay window after a reboot)
# After a reboot the signing clock resumes just past the replay window above the last saved
# timestamp, so any frame at or before the last save (every accepted signed command saves) is a replay.
TS_MARGIN = codec.REPLAY_WINDOW + 1


def _text(v):
    if isinstance(v, (bytes, bytearray)):
        return bytes(v).split(b"\x00")[0].decode()
    return str(v)


def load_key(store, board_root=False):
    """The 32-byte signing key from the data dir (or, on a board, /signing.key as `tailbot keys
    provision` writes it); None when absent or all zeros."""
    raw = store.read_bytes(KEY_FILE)
    if raw is None and board_root:
        try:
            with open("/" + KEY_FILE, "rb") as f:
                raw = f.read()
        except OSError:
            raw = None
    if raw is None:
        return None
    if len(raw) != 32:              # not raw bytes: 64 hex digits (a raw key is never stripped: its
        raw = raw.strip()           # first or last byte may be whitespace, 1 random key in 22)
        if len(raw) != 64:
            return None
        import binascii

        try:
            raw = binascii.unhexlify(raw)
        except ValueError:
            return None
    if raw == bytes(32):
        return None
    return raw


class Link:
    def __init__(self, app):
        self.app = app
        self.hal = app.hal
        self.params = app.params
        self.sysid = app.sysid
        self.signing = None
        self.next_ts_save = 0.0
        key = load_key(self.hal.store, self.hal.name not in ("sim", "fake", "base"))
        if key is not None:
            self._set_signing(key)
        else:
            self.parser = codec.Parser(None)
            self.packer = codec.Packer(self.sysid, COMPID, None)
        self.next_hb = 0.0
        self.next_sys = 0.0
        self.next_pose = 0.0
        self.next_status = 0.0
        self.next_dock = 0.0
        self.next_heap = 0.0
        self.next_heap_report = HEAP_SAMPLE_S
        self.heap_peak = 0         # largest live heap (bytes after a collection) since boot
        self.param_i = -1          # next index of a PARAM_REQUEST_LIST stream (-1: none)
        self.texts = []
        self.up = None             # mission upload state: [count, segments, next, t_req, retries, sys, comp, header]
        self.oom = [0, 0, -1]      # sysid, compid, segments (>= 0: pending) of an upload that hit MemoryError,
        # not yet answered; a list from boot: the error path must not need memory
        self.items = None          # last accepted upload, as its Script (items are rebuilt for a download)
        self.last_hall = -1
        self.rx_bytes = 0
        self.tx_bytes = 0

    def _set_signing(self, key):
        accept = self.params.get("SIGN_REQUIRE") == 0
        self.signing = codec.Signing(key, link_id=0, accept_unsigned=accept)
        # Replay protection across reboots: resume above the last saved signing timestamp.
        raw = self.hal.store.read_bytes(TS_FILE)
        try:
            saved = int(raw) if raw else 0
        except ValueError:
            saved = 0
        if saved > 0:
            self.signing.timestamp = saved + TS_MARGIN
        self.next_ts_save = 0.0
        self.parser = codec.Parser(self.signing)
        self.packer = codec.Packer(self.sysid, COMPID, self.signing)

    # ---- output ---------------------------------------------------------------------------
    def send(self, name, **fields):
        buf = self.packer.pack_view(name, **fields)   # no bytes copy per frame: the UART takes the view
        self.tx_bytes += len(buf)
        self.hal.uart.write(buf)

    def statustext(self, severity, text):
        if len(self.texts) >= STATUSTEXT_QUEUE:
            self.texts.pop(0)
        self.texts.append((severity, text))
        self.hal.log("[%d] %s" % (severity, text))

    def ack(self, m, result, reason=None):
        f = m.fields
        self.send("COMMAND_ACK", command=f["command"], result=result,
                  target_system=m.sysid, target_component=m.compid)
        if reason:
            self.statustext(_MAV_SEVERITY_WARNING if result else _MAV_SEVERITY_INFO, reason)

    def param_value(self, i):
        p = self.params
        self.send("PARAM_VALUE", param_id=p.name(i), param_value=float(p.values[i]),
                  param_type=_MAV_PARAM_TYPE_INT32 if p.is_int(i) else _MAV_PARAM_TYPE_REAL32,
                  param_count=p.count(), param_index=i)

    # ---- input ----------------------------------------------------------------------------
    def _for_me(self, f):
        ts = f.get("target_system", 0)
        return ts == 0 or ts == self.sysid

    def poll(self, now):
        data = self.hal.uart.read()
        if data:
            self.rx_bytes += len(data)
            self.parser.feed(data)
        while True:
            m = self.parser.get()
            if m is None:
                break
            if m.sysid == self.sysid and m.compid == COMPID:
                continue  # our own echo
            try:
                self.handle(m, now)
            except Exception as exc:  # a bad frame must never stop the control loop
                self.statustext(_MAV_SEVERITY_ERROR, "link: %s: %s" % (m.name, exc))
            if m.signed and self.signing is not None and m.msgid in _SAVE_TS_ON:
                self.save_ts()
        if self.oom[2] >= 0:
            self._answer_oom()
        up = self.up
        if up is not None and now - up[3] > MISSION_RETRY_S:
            if up[4] >= MISSION_RETRIES:
                self.up = None
                self.statustext(_MAV_SEVERITY_WARNING, "mission upload timed out")
            else:
                up[4] += 1
                self._request_item(now)

    def handle(self, m, now):
        mid = m.msgid
        f = m.fields
        app = self.app
        if mid == _ID_HEARTBEAT:
            if f["type"] == _MAV_TYPE_GCS:
                app.gcs_heartbeat(now)
        elif mid == _ID_TAILBOT_POSE:
            if m.compid == COMPID:
                return  # another car's own-pose telemetry on a shared radio, not tracker feedback
            app.pose(now, f["entity"], f["x"], f["y"], f["theta"], f["vx"], f["vy"], f["flags"])
        elif mid == _ID_ATT_POS_MOCAP:
            if m.compid == COMPID:
                return
            q = f["q"]
            yaw = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
            app.pose(now, 0, f["x"], f["y"], yaw, 0.0, 0.0, 1)
        elif not self._for_me(f):
            return
        elif mid == _ID_COMMAND_LONG:
            self.command(m, now)
        elif mid == _ID_PARAM_REQUEST_LIST:
            self.param_i = 0
        elif mid == _ID_PARAM_REQUEST_READ:
            i = f["param_index"]
            if i < 0:
                i = self.params_index(_text(f["param_id"]))
            if 0 <= i < self.params.count():
                self.param_value(i)
            else:
                self.statustext(_MAV_SEVERITY_WARNING, "no such parameter %s" % _text(f["param_id"]))
        elif mid == _ID_PARAM_SET:
            self.param_set(f)
        elif mid == _ID_MISSION_COUNT:
            self.mission_count(m, now)
        elif mid == _ID_MISSION_ITEM_INT:
            self.mission_item(m, now)
        elif mid == _ID_MISSION_REQUEST_LIST:
            if f.get("mission_type", 0) == _MAV_MISSION_TYPE_MISSION:
                n = len(self.items.segments) + 1 if self.items else 0
                self.send("MISSION_COUNT", target_system=m.sysid, target_component=m.compid, count=n,
                          mission_type=0)
            else:
                self.send("MISSION_COUNT", target_system=m.sysid, target_component=m.compid, count=0,
                          mission_type=f.get("mission_type", 0))
        elif mid == _ID_MISSION_REQUEST_INT or mid == _ID_MISSION_REQUEST:
            self.mission_send_item(m)
        elif mid == _ID_MISSION_ACK:
            pass
        elif mid == _ID_MISSION_CLEAR_ALL:
            reason = app.executor.clear()
            if reason is None:
                self.items = None
            self.send("MISSION_ACK", target_system=m.sysid, target_component=m.compid,
                      type=_MAV_MISSION_DENIED if reason else _MAV_MISSION_ACCEPTED,
                      mission_type=f.get("mission_type", 0))
            if reason:
                self.statustext(_MAV_SEVERITY_WARNING, reason)
        elif mid == _ID_SETUP_SIGNING:
            self.setup_signing(m)
        elif mid == _ID_TIMESYNC:
            if f["tc1"] == 0:
                self.send("TIMESYNC", tc1=self.app.now_us * 1000, ts1=f["ts1"])

    def params_index(self, name):
        from params import INDEX

        return INDEX.get(name, -1)

    def param_set(self, f):
        name = _text(f["param_id"])
        i = self.params_index(name)
        if i < 0:
            self.statustext(_MAV_SEVERITY_WARNING, "PARAM_SET: unknown parameter " + name)
            return
        v = f["param_value"]
        if math.isfinite(v):
            v = float("%.7g" % v)   # the wire carries float32: store the short decimal the GCS meant
        err = self.params.set(name, v)
        if err is not None:
            self.statustext(_MAV_SEVERITY_WARNING, "PARAM_SET rejected: " + err)
        else:
            self.app.param_changed(name)
        self.param_value(i)   # the current (possibly unchanged) value, as the protocol requires

    def setup_signing(self, m):
        # Accept a key change only over an already-signed link, or on first setup.
        if self.signing is not None and not m.signed:
            self.statustext(_MAV_SEVERITY_WARNING, "SETUP_SIGNING must be signed with the current key")
            return
        key = bytes(m.fields["secret_key"])
        store = self.hal.store
        if key == bytes(32):
            store.remove(KEY_FILE)
            self.signing = None
            self.parser = codec.Parser(None)
            self.packer = codec.Packer(self.sysid, COMPID, None)
            self.statustext(_MAV_SEVERITY_NOTICE, "signing disabled")
            return
        store.write_bytes(KEY_FILE, key)
        self._set_signing(key)
        ts = m.fields.get("initial_timestamp", 0)
        if ts > self.signing.timestamp:
            self.signing.timestamp = ts
        self.statustext(_MAV_SEVERITY_NOTICE, "signing enabled")

    # ---- commands -------------------------------------------------------------------------
    def command(self, m, now):
        f = m.fields
        cmd = f["command"]
        ps = (f["param1"], f["param2"], f["param3"], f["param4"], f["param5"], f["param6"], f["param7"])
        for k in range(7):
            v = ps[k]
            if not math.isfinite(v):
                self.ack(m, _MAV_RESULT_DENIED, "cmd %d denied: param%d is not finite" % (cmd, k + 1))
                return
        if cmd == _MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES or (cmd == _MAV_CMD_REQUEST_MESSAGE
                                                               and ps[0] == _ID_AUTOPILOT_VERSION):
            self.ack(m, _MAV_RESULT_ACCEPTED)
            self.autopilot_version()
            return
        result, reason = self.app.command(cmd, ps, now)
        self.ack(m, result, reason)
        if cmd == _MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and result == _MAV_RESULT_ACCEPTED:
            self.app.reboot_pending = True

    def autopilot_version(self):
        import version

        version.register()
        sw, fw, dia = version.load(self.hal.store)
        self.send("AUTOPILOT_VERSION", flight_sw_version=sw, flight_custom_version=fw,
                  middleware_custom_version=dia, uid=self.sysid,
                  capabilities=_MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | _MAV_PROTOCOL_CAPABILITY_MISSION_INT
                  | _MAV_PROTOCOL_CAPABILITY_MAVLINK2)

    # ---- missions (motion scripts) ---------------------------------------------------------
    def mission_ack(self, sysid, compid, result, reason=None):
        self.send("MISSION_ACK", target_system=sysid, target_component=compid, type=result, mission_type=0)
        if reason:
            self.statustext(_MAV_SEVERITY_WARNING, reason)

    def mission_count(self, m, now):
        f = m.fields
        if f.get("mission_type", 0) != _MAV_MISSION_TYPE_MISSION:
            self.mission_ack(m.sysid, m.compid, _MAV_MISSION_UNSUPPORTED, "only mission_type MISSION is supported")
            return
        n = f["count"]
        if self.app.executor.state == 2:
            self.mission_ack(m.sysid, m.compid, _MAV_MISSION_DENIED, "upload denied: a script is running")
            return
        if n < 2 or n > MAX_ITEMS:
            self.mission_ack(m.sysid, m.compid, _MAV_MISSION_NO_SPACE if n > MAX_ITEMS else _MAV_MISSION_INVALID,
                             "script needs a header and 1..%d segments, got %d items" % (MAX_ITEMS - 1, n))
            return
        try:
            self.up = [n, S.Packed(n - 1), 0, now, 0, m.sysid, m.compid, None]
        except MemoryError:
            self._no_space(m.sysid, m.compid, n - 1)
            return
        self._request_item(now)

    def _no_space(self, sysid, compid, n):
        """An upload that hit MemoryError: drop it, and tell the GCS why (MAV_MISSION_NO_SPACE and a
        STATUSTEXT) instead of leaving it to time out on a mission item that never comes. If even the
        answer finds no memory, the next tick sends it (poll)."""
        self.up = None
        oom = self.oom
        oom[0] = sysid
        oom[1] = compid
        oom[2] = n
        self._answer_oom()

    def _answer_oom(self):
        import gc

        gc.collect()
        oom = self.oom
        try:
            self.send("MISSION_ACK", target_system=oom[0], target_component=oom[1], type=_MAV_MISSION_NO_SPACE,
                      mission_type=0)
        except MemoryError:
            return
        n = oom[2]
        oom[2] = -1
        self.statustext(_MAV_SEVERITY_WARNING, "upload: out of memory (%d segments, %d B free)" % (
            n, gc.mem_free() if hasattr(gc, "mem_free") else -1))

    def _request_item(self, now):
        up = self.up
        up[3] = now
        self.send("MISSION_REQUEST_INT", target_system=up[5], target_component=up[6], seq=up[2], mission_type=0)

    def mission_item(self, m, now):
        """One item of an upload, validated as it arrives (only Segments are kept, not the items)."""
        up = self.up
        f = m.fields
        if up is None or f.get("mission_type", 0) != 0:
            return
        seq = f["seq"]
        if seq != up[2]:
            if seq < up[2]:
                return  # a retransmitted duplicate
            self.mission_ack(up[5], up[6], _MAV_MISSION_INVALID_SEQUENCE, "mission item %d out of sequence" % seq)
            self.up = None
            return
        try:
            self._item(up, seq, f, m, now)
        except MemoryError:
            self._no_space(m.sysid, m.compid, up[0] - 1)

    def _item(self, up, seq, f, m, now):
        try:
            if seq == 0:
                h = S.header_of(f)
                if h[1] != up[0] - 1:
                    raise ValueError("header says %d segments but the mission has %d items" % (h[1], up[0]))
                up[7] = h
            else:
                up[1].append(S.segment_of(f))
        except ValueError as exc:
            self.up = None
            self.mission_ack(m.sysid, m.compid, _MAV_MISSION_INVALID, "script rejected: %s" % exc)
            return
        up[2] += 1
        up[4] = 0
        if up[2] < up[0]:
            self._request_item(now)
            return
        self.up = None
        h = up[7]
        try:
            scr = S.Script(h[0], up[1], target=h[2], role=h[3])
        except ValueError as exc:
            self.mission_ack(m.sysid, m.compid, _MAV_MISSION_INVALID, "script rejected: %s" % exc)
            return
        reason = self.app.executor.load(scr)
        if reason is not None:
            self.mission_ack(m.sysid, m.compid, _MAV_MISSION_DENIED, reason)
            return
        self.items = scr
        self.mission_ack(m.sysid, m.compid, _MAV_MISSION_ACCEPTED)
        self.statustext(_MAV_SEVERITY_INFO, "script %d loaded (%d segments)" % (scr.script_id, len(scr.segments)))

    def mission_send_item(self, m):
        f = m.fields
        seq = f["seq"]
        scr = self.items
        if scr is None or seq > len(scr.segments):
            self.mission_ack(m.sysid, m.compid, _MAV_MISSION_INVALID_SEQUENCE, "no mission item %d" % seq)
            return
        it = S.mission_item(scr, seq, m.sysid, m.compid)
        self.send("MISSION_ITEM_INT", **it)

    # ---- periodic telemetry ---------------------------------------------------------------
    def service(self, now):
        app = self.app
        p = self.params
        if now >= self.next_hb:
            self.next_hb = now + 1.0
            self.send("HEARTBEAT", type=_MAV_TYPE_GROUND_ROVER, autopilot=_MAV_AUTOPILOT_GENERIC,
                      base_mode=app.base_mode(), custom_mode=app.mode, system_status=app.system_status())
        if now >= self.next_sys:
            self.next_sys = now + 1.0
            esc = self.hal.esc
            st = self.parser.stats
            self.send("SYS_STATUS", load=int(app.load_permille), voltage_battery=int(esc.volts * 1000) & 0xFFFF,
                      current_battery=int(esc.amps * 100), battery_remaining=-1,
                      errors_comm=min(65535, st["bad_crc"] + st["bad_signature"]),
                      onboard_control_sensors_present=0x200000 | 0x8000,
                      onboard_control_sensors_enabled=0x200000 | 0x8000,
                      onboard_control_sensors_health=0x200000 | (0x8000 if app.estop is False else 0))
            ex = app.executor
            if ex.script is not None and ex.state >= 2:
                sid = ex.script_id()
                self.send("TAILBOT_EXEC_LOG", script_id=sid, boot_count=app.journal.boot,
                          runs=app.journal.runs.get(sid, 0))
        hz = p.get("SR_POSE_HZ")
        if hz > 0 and now >= self.next_pose:
            self.next_pose = now + 1.0 / hz
            est = app.est
            self.send("TAILBOT_POSE", time_usec=app.now_us, x=est.x, y=est.y, theta=est.theta,
                      vx=est.v * math.cos(est.theta), vy=est.v * math.sin(est.theta), omega=est.omega,
                      entity=0, flags=(1 if est.valid else 0) | (2 if app.out.speed == 0.0 else 0))
        ex = app.executor
        hz = p.get("SR_STATUS_HZ")
        # a finished script's last status is repeated at 1 Hz: on a lossy link the single on-change
        # frame may be lost and the GCS would never learn the outcome
        if ex.changed or (ex.state == 2 and hz > 0 and now >= self.next_status) or \
                (ex.state > 2 and ex.script is not None and now >= self.next_status):
            self.next_status = now + (1.0 / hz if hz > 0 and ex.state == 2 else 1.0)
            ex.changed = False
            self.send("TAILBOT_SCRIPT_STATUS", script_id=ex.script_id(), progress=ex.progress,
                      distance=ex.distance, segment=(ex.index + 1) if ex.state >= 2 else 0,
                      n_segments=ex.n_segments(), state=ex.state, reason=ex.reason)
        hall = app.hall
        if hall != self.last_hall or now >= self.next_dock:
            self.last_hall = hall
            self.next_dock = now + 1.0
            scr = ex.script
            self.send("TAILBOT_DOCK_STATUS", hall=hall, role=scr.role if scr is not None else 0, partner=0)
        if self.param_i >= 0:
            n = p.count()
            for _ in range(PARAMS_PER_TICK):
                self.param_value(self.param_i)
                self.param_i += 1
                if self.param_i >= n:
                    self.param_i = -1
                    break
        if self.signing is not None and now >= self.next_ts_save:
            self.next_ts_save = now + TS_SAVE_S
            self.save_ts()
        if now >= self.next_heap:
            self.next_heap = now + HEAP_SAMPLE_S
            self.heap(now)
        if self.texts:
            sev, text = self.texts.pop(0)
            self.send("STATUSTEXT", severity=sev, text=text[:50])

    def heap(self, now):
        """Sample the live heap (after a collection: garbage is not use) and report it every HEAP_REPORT_S:
        the ground station records it per run, and a soak sees a leak as a peak that grows run by run."""
        import gc

        if not hasattr(gc, "mem_alloc"):     # CPython (--python cpython): no MicroPython heap to report
            return
        gc.collect()
        live = gc.mem_alloc()
        if live > self.heap_peak:
            self.heap_peak = live
        if now >= self.next_heap_report:
            self.next_heap_report = now + HEAP_REPORT_S
            self.statustext(_MAV_SEVERITY_DEBUG, "heap %d peak %d free %d" % (live, self.heap_peak, gc.mem_free()))

    def save_ts(self):
        self.hal.store.write_bytes(TS_FILE, str(self.signing.timestamp).encode())

    def fault(self, now_ms, code, detail):
        self.send("TAILBOT_FAULT", time_boot_ms=now_ms, code=code, detail=detail)

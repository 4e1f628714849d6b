# sim backend: docs/interfaces.md section 4. One JSON line in (sensors + radio rx), one JSON line
# out (actuators + radio tx) per tick; the orchestrator owns time (lockstep). Radio bytes may also
# come ahead of the tick line in {"rx+": "hex"} lines (the runner splits large bursts so that no
# line needs a large contiguous block of a small heap); they go into one preallocated buffer.
# A line may be framed: "@" + 4 hex digits of its byte count, then the line. The hello offers it
# ("frames": 1): MicroPython's unbuffered stdin reads a plain line one byte per system call
# (~150 reads, ~175 us per tick line on x64), a framed one in three reads, into a preallocated buffer.
import binascii
import gc as _gc
import json
import sys

import hal

if not hasattr(_gc, "mem_alloc"):   # CPython: no heap figures
    _gc = None

HEAP_SAMPLE = 100     # ticks between peak-heap samples (one gc.collect(); HIL figures only)
RX_BUF = 1024         # radio bytes per tick held without allocating (57600 baud = 576 per 10 ms tick)
LINE_BUF = 512        # framed line bytes held without allocating (a tick line with 96 radio bytes: ~400)
_MICROPYTHON = sys.implementation.name == "micropython"


class SimOdometry(hal.Odometry):
    def __init__(self):
        self.odo = 0.0
        self.gyro = 0.0

    def distance(self):
        return self.odo

    def yaw_rate(self):
        return self.gyro


class SimHall(hal.Hall):
    def __init__(self):
        self.value = 0

    def state(self):
        return self.value


class SimUart(hal.Uart):
    def __init__(self):
        self.rx = None
        self.tx = bytearray()
        self.buf = bytearray(RX_BUF)
        self.mv = memoryview(self.buf)
        self.n = 0

    def add(self, hexdata):
        """Append radio bytes given as hex to this tick's receive buffer."""
        if not hexdata:
            return
        data = binascii.unhexlify(hexdata)
        k = len(data)
        if self.n + k > len(self.buf):      # a burst bigger than the buffer: grow it once
            nb = bytearray(2 * (self.n + k))
            nb[0:self.n] = self.mv[0:self.n]
            self.buf = nb
            self.mv = memoryview(nb)
        self.mv[self.n:self.n + k] = data
        self.n += k
        self.rx = self.mv[0:self.n]

    def read(self):
        data = self.rx
        self.rx = None
        self.n = 0
        return data

    def write(self, data):
        self.tx.extend(data)


class SimClock(hal.Clock):
    def __init__(self):
        self.t = 0

    def now_us(self):
        return self.t


class SimHal(hal.Hal):
    name = "sim"
    lockstep = True

    def __init__(self, store, stdin=None, stdout=None):
        hal.Hal.__init__(self, store)
        self.stdin = stdin or sys.stdin
        self.stdout = stdout or sys.stdout
        # framed lines only under MicroPython: CPython's buffered text readline is already one read
        self._bin = getattr(self.stdin, "buffer", None) if _MICROPYTHON else None
        self._line = bytearray(LINE_BUF if self._bin is not None else 0)
        self._lmv = memoryview(self._line)
        self.odo = SimOdometry()
        self.hall = SimHall()
        self.uart = SimUart()
        self.clock = SimClock()
        self.reboot_requested = False
        self.ticks = 0
        self.heap_live = self.heap_free = self.heap_boot = 0
        self.heap_peak = -1 if _gc is None else 0

    def hello(self, sysid, tick_us):
        msg = {"hello": "tailbot", "tick_us": tick_us, "sysid": sysid}
        if self._bin is not None:
            msg["frames"] = 1
        self._write(msg)

    def _write(self, obj):
        self.stdout.write(json.dumps(obj))
        self.stdout.write("\n")
        self.stdout.flush()

    def begin_tick(self, period_us):
        while True:
            msg = self._next_message()
            if msg is None:
                return False
            more = msg.get("rx+")
            if more is None:
                break
            self.uart.add(more)             # radio bytes ahead of the tick line
        if "quit" in msg:
            self.heap_report()
            return False
        self.clock.t = int(msg.get("t", self.clock.t))
        self.odo.odo = float(msg.get("odo", self.odo.odo))
        self.odo.gyro = float(msg.get("gyro", 0.0))
        self.hall.value = int(msg.get("hall", 0))
        esc = msg.get("esc")
        if esc:
            self.esc.rpm = float(esc.get("rpm", 0.0))
            self.esc.volts = float(esc.get("volts", 0.0))
            self.esc.amps = float(esc.get("amps", 0.0))
        self.uart.add(msg.get("rx"))
        return True

    def _next_message(self):
        """The next JSON line from the orchestrator as a dict (None at end of input); blank lines skipped."""
        while True:
            line = self._read_line()
            if line is None:
                return None
            if line:
                try:
                    return json.loads(line)
                except ValueError:
                    raise ValueError("sim link: tick line is not JSON: %r" % bytes(line[:80])) from None

    def _read_line(self):
        """One line, framed or plain (empty for a blank line, None at end of input)."""
        if self._bin is None:
            line = self.stdin.readline()
            return line.strip() if line else None
        first = self._bin.read(1)
        if not first:
            return None
        if first == b"\n":
            return b""
        if first != b"@":
            return (first + self._bin.readline()).strip()
        return self._framed()

    def _framed(self):
        """The line after an "@" header: 4 hex digits of its length, then the bytes (into the line buffer)."""
        head = self._bin.read(4)
        if len(head) < 4:
            return None
        n = 0
        for c in head:
            n = n * 16 + (c - 48 if c < 58 else (c | 32) - 87)
        if n > len(self._line):             # a line longer than the buffer: grow it once
            self._line = bytearray(2 * n)
            self._lmv = memoryview(self._line)
        got = 0
        while got < n:
            k = self._bin.readinto(self._lmv[got:n])
            if not k:
                return None
            got += k
        if n <= 1:
            return b""
        return self._lmv[0:n]                 # MicroPython's json.loads reads a memoryview

    def end_tick(self):
        self.ticks += 1
        if self.ticks % HEAP_SAMPLE == 0 or self.ticks == 1:
            self._sample_heap()
            if self.ticks == 1:
                self.heap_boot = self.heap_live
        # Written in small pieces, not json.dumps of one dict: a tick line with a few hundred bytes
        # of radio hex would need one contiguous block, which a fragmented small heap may not have.
        w = self.stdout.write
        head = '{"t": %d, "speed": %r, "steer": %r, "hook": %d, "led": %d, "tx": "' % (
            self.clock.t, self.drive.speed, self.steer.angle, self.hook.on, self.led.value)
        tx = self.uart.tx
        if not tx and not self.reboot_requested:
            w(head + '"}\n')               # the usual tick: one write (stdout is unbuffered: one system call)
            self.stdout.flush()
            return
        w(head)
        if tx:
            mv = memoryview(tx)
            for i in range(0, len(tx), 96):
                w(binascii.hexlify(mv[i:i + 96]).decode())
            self.uart.tx = bytearray()
        w('", "reboot": 1}\n' if self.reboot_requested else '"}\n')
        self.stdout.flush()

    def heap_report(self):
        """One stderr line at shutdown for the harness: live heap now, the peak live heap (sampled
        after a collection once per HEAP_SAMPLE ticks) and the live heap after the first tick."""
        self._sample_heap()
        if self.heap_peak >= 0:
            self.log("heap: live %d free %d peak %d boot %d" % (self.heap_live, self.heap_free, self.heap_peak,
                                                                 self.heap_boot))

    def _sample_heap(self):
        if _gc is None:
            return
        _gc.collect()
        self.heap_live = _gc.mem_alloc()
        self.heap_free = _gc.mem_free()
        if self.heap_live > self.heap_peak:
            self.heap_peak = self.heap_live

    def reboot(self):
        # The runner restarts the process with the same data dir when it sees "reboot": 1.
        self.reboot_requested = True


def make(cfg, data_dir):
    return SimHal(hal.Store(data_dir))

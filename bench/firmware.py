"""Firmware tick cost under real MicroPython: per-tick time and heap for a running script.

Runs the real App (sensors -> link -> executor -> controller -> failsafe) on an in-process fake HAL
(kinematic car, GCS heartbeats 2 Hz, tracker pose 20 Hz, telemetry out), times app.tick() with
time.ticks_us and tracks gc.mem_alloc(). Baseline in the same run: the idle tick (no script).
Targets: median running tick <= 2 ms; no retained heap growth over 10,000 ticks after warm-up.

    .venv/bin/python bench/firmware.py [--ticks 10000] [--python micropython|cpython]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

MP_BENCH = r'''
import sys, gc, math
ROOT = sys.argv[1]; DATA = sys.argv[2]; N = int(sys.argv[3])
for p in (ROOT + "/firmware", ROOT):
    sys.path.insert(0, p)
try:
    from time import ticks_us, ticks_diff
except ImportError:
    import time
    def ticks_us():
        return time.perf_counter_ns() // 1000
    def ticks_diff(a, b):
        return a - b
import hal
from app import App
from protocol import codec
from protocol.script import Script, Segment

class Clock(hal.Clock):
    t = 0
    def now_us(self):
        return self.t

class Odo(hal.Odometry):
    def __init__(self):
        self.odo = 0.0; self.gyro = 0.0
    def distance(self):
        return self.odo
    def yaw_rate(self):
        return self.gyro

class Uart(hal.Uart):
    def __init__(self):
        self.rx = None; self.n_tx = 0
    def read(self):
        d = self.rx; self.rx = None; return d
    def write(self, data):
        self.n_tx += len(data)

class H(hal.Hal):
    def __init__(self):
        hal.Hal.__init__(self, hal.Store(DATA))
        self.clock = Clock(); self.odo = Odo(); self.uart = Uart()
    def log(self, text):
        pass

h = H()
app = App(h, 1)
gcs = codec.Packer(255, 190)
trk = codec.Packer(254, 197)
st = {"x": 0.0, "y": 0.0, "th": 0.0, "v": 0.0}

def ground(k):
    t = h.clock.t
    rx = None
    if k % 50 == 0:
        rx = gcs.pack("HEARTBEAT", type=6, autopilot=8)
    if k % 5 == 0:
        f = trk.pack("TAILBOT_POSE", time_usec=t, x=st["x"], y=st["y"], theta=st["th"], entity=0, flags=1)
        rx = f if rx is None else rx + f
    h.uart.rx = rx

def car():
    dt = 0.01
    st["v"] += (h.drive.speed - st["v"]) * 0.5
    om = st["v"] * math.tan(h.steer.angle) / 0.16
    st["x"] += st["v"] * dt * math.cos(st["th"]); st["y"] += st["v"] * dt * math.sin(st["th"])
    st["th"] += om * dt
    h.odo.odo += st["v"] * dt; h.odo.gyro = om
    h.clock.t += 10000

from array import array
NB = 4096
hist = array("I", [0] * (NB + 1))   # 1 us bins, last bin = overflow (no per-tick list: board-sized heap)
mx = [0]
def phase(n, k0):
    for i in range(NB + 1):
        hist[i] = 0
    mx[0] = 0
    for k in range(n):
        ground(k0 + k)
        t0 = ticks_us()
        app.tick()
        d = ticks_diff(ticks_us(), t0)
        hist[d if d < NB else NB] += 1
        if d > mx[0]:
            mx[0] = d
        car()

def pct(q):
    total = 0
    for i in range(NB + 1):
        total += hist[i]
    want = q * total
    c = 0
    for i in range(NB + 1):
        c += hist[i]
        if c >= want:
            return i
    return NB

WARM = 500
phase(2000, 0)
idle_med = pct(0.5)
scr = Script(1, [Segment("LINE", 0.4, 0, 60.0, 0.0, 0.5, 0.0),
                 Segment("WIND", 0.4, 4, 3600.0, 20.0, 0.5, 0.4, 0.4)])
assert app.executor.load(scr) is None
app.command(400, (1.0, 0, 0, 0, 0, 0, 0), app.now)
r, why = app.start_script(1, app.now)
assert r == 0, why
phase(WARM, 2000)
gc.collect(); m0 = gc.mem_alloc()
phase(N, 2000 + WARM)
running = app.executor.state == 2
gc.collect(); m1 = gc.mem_alloc()
run_med = pct(0.5); run_p95 = pct(0.95); run_p99 = pct(0.99); run_max = mx[0]
# allocation rate with the collector off
gc.collect(); gc.disable(); a0 = gc.mem_alloc()
phase(100, 2000 + WARM + N)
a1 = gc.mem_alloc(); gc.enable()
t0 = ticks_us(); gc.collect(); gc_us = ticks_diff(ticks_us(), t0)
print("RESULT " + repr({"idle_med": idle_med, "run_med": run_med, "run_p95": run_p95,
      "run_p99": run_p99, "run_max": run_max, "heap_before": m0, "heap_after": m1,
      "alloc_per_tick": (a1 - a0) / 100.0, "gc_us": gc_us, "heap_total": gc.mem_alloc() + gc.mem_free(), "still_running": running, "tx_bytes": h.uart.n_tx,
      "progress": app.executor.progress, "segment": app.executor.index + 1}).replace("'", '"').replace("True", "true").replace("False", "false"))
'''


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ticks", type=int, default=10000)
    ap.add_argument("--python", default="micropython", choices=["micropython", "cpython"])
    ap.add_argument("--heap", default="256k", help="MicroPython heap size (-X heapsize), board-like by default")
    args = ap.parse_args()
    if args.python == "micropython":
        exe = Path(sys.executable).parent / "micropython"
        cmd = [str(exe) if exe.exists() else (shutil.which("micropython") or "micropython"), "-X",
               "heapsize=" + args.heap]
    else:
        cmd = [sys.executable]
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "bench_mp.py"
        script.write_text(MP_BENCH)
        r = subprocess.run(cmd + [str(script), str(ROOT), tmp + "/data", str(args.ticks)], capture_output=True,
                           text=True, timeout=600)
    if r.returncode != 0:
        print(r.stdout + r.stderr, file=sys.stderr)
        return 1
    line = next(x for x in r.stdout.splitlines() if x.startswith("RESULT "))
    res = json.loads(line[7:])
    growth = res["heap_after"] - res["heap_before"]
    print("firmware tick under %s, %d ticks of a running script (line + wind), 100 Hz lockstep" % (args.python,
                                                                                                 args.ticks))
    print("  idle tick median     %6d us   (baseline)" % res["idle_med"])
    print("  running tick median  %6d us   ratio vs idle %.2f   target <= 2000 us: %s" % (
        res["run_med"], res["run_med"] / max(1, res["idle_med"]), "OK" if res["run_med"] <= 2000 else "MISSED"))
    print("  running p95 / p99 / max  %d / %d / %d us" % (res["run_p95"], res["run_p99"], res["run_max"]))
    print("  heap after warm-up %d B, after %d ticks %d B: growth %+d B   target 0: %s" % (
        res["heap_before"], args.ticks, res["heap_after"], growth, "OK" if growth <= 0 else "MISSED"))
    print("  transient allocation  %.0f B/tick (boxed floats; reclaimed by the GC); one gc.collect() %d us "
          "on a %d kB heap" % (res["alloc_per_tick"], res.get("gc_us", 0), res.get("heap_total", 0) // 1024))
    print("  script still running at the end: %s (segment %d, progress %.2f); telemetry %d B" % (
        res["still_running"], res["segment"], res["progress"], res["tx_bytes"]))
    if args.python == "micropython":
        _sim_link_figures()
    return 0


def _sim_link_figures(n: int = 2000) -> None:
    """Round trip of one lockstep tick through hil.firmware_runner (JSON lines over pipes), per interpreter."""
    import statistics
    import time

    sys.path.insert(0, str(ROOT))
    from hil.firmware_runner import FirmwareProcess
    from hil.kinematic import KinematicWorld

    med = {}
    for py in ("micropython", "cpython"):
        with tempfile.TemporaryDirectory() as tmp:
            w = KinematicWorld()
            w.add_car(1)
            fw = FirmwareProcess(1, tmp, python=py)
            fw.start()
            times = []
            for k in range(n):
                t0 = time.perf_counter()
                act, _tx = fw.tick(k * fw.tick_us, w.sensors(1), b"")
                times.append(time.perf_counter() - t0)
                w.set_command(1, act["speed"], act["steer"], act["hook"])
                w.step(fw.tick_us * 1e-6)
            fw.close()
            med[py] = statistics.median(times[100:]) * 1e6
    print("  sim-link round trip per tick (runner <-> firmware process): micropython %.0f us, cpython %.0f us "
          "(ratio %.2f)" % (med["micropython"], med["cpython"], med["micropython"] / med["cpython"]))


if __name__ == "__main__":
    sys.exit(main())

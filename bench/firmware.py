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

times = [0] * N
def phase(n, k0):
    for k in range(n):
        ground(k0 + k)
        t0 = ticks_us()
        app.tick()
        times[k] = ticks_diff(ticks_us(), t0)
        car()

WARM = 500
phase(2000, 0)
idle = sorted(times[:2000])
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
gc.collect(); m1 = gc.mem_alloc()   # measured before any result list is built
run = sorted(times)
# allocation rate with the collector off
gc.collect(); gc.disable(); a0 = gc.mem_alloc()
phase(100, 2000 + WARM + N)
a1 = gc.mem_alloc(); gc.enable()
def pct(s, q):
    return s[min(len(s) - 1, int(q * len(s)))]
print("RESULT " + repr({"idle_med": pct(idle, 0.5), "run_med": pct(run, 0.5), "run_p95": pct(run, 0.95),
      "run_p99": pct(run, 0.99), "run_max": run[-1], "heap_before": m0, "heap_after": m1,
      "alloc_per_tick": (a1 - a0) / 100.0, "still_running": running, "tx_bytes": h.uart.n_tx,
      "progress": app.executor.progress, "segment": app.executor.index + 1}).replace("'", '"').replace("True", "true").replace("False", "false"))
'''


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ticks", type=int, default=10000)
    ap.add_argument("--python", default="micropython", choices=["micropython", "cpython"])
    args = ap.parse_args()
    if args.python == "micropython":
        exe = Path(sys.executable).parent / "micropython"
        cmd = [str(exe) if exe.exists() else (shutil.which("micropython") or "micropython")]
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
    print("  transient allocation  %.0f B/tick (boxed floats; reclaimed by the GC)" % res["alloc_per_tick"])
    print("  script still running at the end: %s (segment %d, progress %.2f); telemetry %d B" % (
        res["still_running"], res["segment"], res["progress"], res["tx_bytes"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())

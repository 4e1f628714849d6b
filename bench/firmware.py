"""Firmware tick cost and heap under real MicroPython, at the board's heap.

Runs the real App (sensors -> link -> executor -> controller -> failsafe) from the .mpy build (as a
board loads it) on an in-process fake HAL (kinematic car, GCS heartbeats 2 Hz, tracker pose 20 Hz,
telemetry out), times app.tick() with time.ticks_us and tracks gc.mem_alloc(). Per heap: live heap
after boot and after the mission, peak, allocation per tick, GC pause (an explicit gc.collect()
every 50 ticks) p50/p99/max, tick p50/p99/max. Baselines in the same run: the idle tick, and the
same run at 4M (the HIL's heap before board budgets). Targets: median running tick <= 2 ms; no
retained heap growth over the run.

    .venv/bin/python bench/firmware.py [--ticks 10000] [--heap SIZE] [--python micropython|cpython]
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
ROOT = __ROOT__; DATA = __DATA__; N = __N__
from array import array
FINE = 1024                          # 1 us bins up to 1 ms, then 64 us bins up to ~33 ms
COARSE = 64
NBINS = FINE + 512
hist = array("H", bytes(2 * NBINS))  # preallocated before boot: a board-sized heap has no room for lists
ghist = array("H", bytes(2 * NBINS))  # gc.collect() pause bins

def _bin(d):
    if d < FINE:
        return d
    b = FINE + (d - FINE) // COARSE
    return b if b < NBINS else NBINS - 1

gc.collect(); base_live = gc.mem_alloc()   # the interpreter + this bench script, before the firmware
sys.path.insert(0, ROOT)
try:
    from micropython import mem_peak
except ImportError:
    mem_peak = None
try:
    from time import ticks_us, ticks_diff
except ImportError:
    import time
    def ticks_us():
        return time.perf_counter_ns() // 1000
    def ticks_diff(a, b):
        return a - b
import main                          # the firmware's own boot: its modules one at a time, a collection after
main.load_modules()                  # each (imported here in one go they fragmented the heap: MemoryError at 128k)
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
gc.collect(); boot_live = gc.mem_alloc()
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

mx = [0, 0, 0]                      # max tick, max gc pause, peak live heap

def phase(n, k0, gcs=False):
    for i in range(NBINS):
        hist[i] = 0
    mx[0] = 0
    for k in range(n):
        ground(k0 + k)
        t0 = ticks_us()
        app.tick()
        d = ticks_diff(ticks_us(), t0)
        hist[_bin(d)] += 1
        if d > mx[0]:
            mx[0] = d
        car()
        if gcs and k % 50 == 49:
            t0 = ticks_us()
            gc.collect()
            d = ticks_diff(ticks_us(), t0)
            ghist[_bin(d)] += 1
            if d > mx[1]:
                mx[1] = d
            a = gc.mem_alloc()
            if a > mx[2]:
                mx[2] = a

def pct(q, hh=hist):
    total = 0
    for i in range(NBINS):
        total += hh[i]
    want = q * total
    c = 0
    for i in range(NBINS):
        c += hh[i]
        if c >= want:
            return i if i < FINE else FINE + (i - FINE) * COARSE
    return FINE + (NBINS - FINE) * COARSE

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
phase(1000, 2000 + WARM + N + 100, True)   # GC pauses and peak live heap: gc.collect() every 50 ticks
peak = mx[2]
gc_p50 = pct(0.5, ghist); gc_p99 = pct(0.99, ghist); gc_max = mx[1]
# allocation rate: micropython.mem_total() (bytes allocated so far) where the port has it, with the
# collector on; else with the collector off over a few ticks that fit the heap
try:
    from micropython import mem_total
except ImportError:
    mem_total = None
NA = 1000 if mem_total else max(1, min(100, gc.mem_free() // 8000))
if mem_total:
    a0 = mem_total()
else:
    gc.collect(); gc.disable(); a0 = gc.mem_alloc()
phase(NA, 2000 + WARM + N)
if mem_total:
    a1 = mem_total()
else:
    a1 = gc.mem_alloc(); gc.enable()
t0 = ticks_us(); gc.collect(); gc_us = ticks_diff(ticks_us(), t0)
print("RESULT " + repr({"bench_live": base_live, "boot_live": boot_live, "peak": peak, "gc_p50": gc_p50, "gc_p99": gc_p99, "gc_max": gc_max,
      "mem_peak": mem_peak() if mem_peak else -1, "idle_med": idle_med, "run_med": run_med, "run_p95": run_p95,
      "run_p99": run_p99, "run_max": run_max, "heap_before": m0, "heap_after": m1,
      "alloc_per_tick": (a1 - a0) / NA, "gc_us": gc_us, "heap_total": gc.mem_alloc() + gc.mem_free(), "still_running": running, "tx_bytes": h.uart.n_tx,
      "progress": app.executor.progress, "segment": app.executor.index + 1}).replace("'", '"').replace("True", "true").replace("False", "false"))
'''


def _run(cmd: list[str], build: Path, ticks: int, mpy: bool = True) -> dict | str:
    """One bench run; its RESULT dict, or the firmware's error (e.g. a MemoryError at this heap).

    Under MicroPython the bench script itself is compiled with mpy-cross too, so compiling it does
    not take the board-sized heap the firmware is measured in."""
    with tempfile.TemporaryDirectory() as tmp:
        text = (MP_BENCH.replace("__ROOT__", repr(str(build))).replace("__DATA__", repr(tmp + "/data"))
                .replace("__N__", str(int(ticks))))
        script = Path(tmp) / "bench_mp.py"
        script.write_text(text)
        if mpy:
            from groundstation.fleet.firmware_build import _tool

            subprocess.run([_tool("mpy-cross"), "-o", str(script.with_suffix(".mpy")), str(script)], check=True)
            script.unlink()
            argv = cmd + ["-c", "import sys; sys.path.insert(0, %r); import bench_mp" % tmp]
        else:
            argv = cmd + [str(script)]
        r = subprocess.run(argv, capture_output=True, text=True, timeout=900, cwd=tmp)
    lines = [x for x in r.stdout.splitlines() if x.startswith("RESULT ")]
    if r.returncode != 0 or not lines:
        tail = [x for x in (r.stdout + r.stderr).splitlines() if x.strip()][-3:]
        return " | ".join(x.strip() for x in tail) or f"exit {r.returncode}"
    return json.loads(lines[0][7:])


def _report(label: str, res: dict, ticks: int) -> None:
    growth = res["heap_after"] - res["heap_before"]
    base = res["bench_live"]       # interpreter + bench script: not the firmware's
    print(f"== {label}")
    print("  firmware live heap after boot %.1f kB, after %d mission ticks %.1f kB (growth %+d B, target <= 0: %s); "
          "peak live %.1f kB (bench harness %.1f kB more; heap %d kB)" % (
              (res["boot_live"] - base) / 1024, ticks, (res["heap_after"] - base) / 1024, growth,
              "OK" if growth <= 0 else "MISSED", (res["peak"] - base) / 1024, base / 1024,
              res.get("heap_total", 0) // 1024))
    print("  idle tick median     %6d us   (baseline)" % res["idle_med"])
    print("  running tick p50 / p99 / max  %d / %d / %d us   ratio p50 vs idle %.2f   target p50 <= 2000 us: %s" % (
        res["run_med"], res["run_p99"], res["run_max"], res["run_med"] / max(1, res["idle_med"]),
        "OK" if res["run_med"] <= 2000 else "MISSED"))
    print("  allocation %.0f B/tick; gc.collect() pause p50 / p99 / max  %d / %d / %d us" % (
        res["alloc_per_tick"], res["gc_p50"], res["gc_p99"], res["gc_max"]))
    print("  script still running at the end: %s (segment %d, progress %.2f); telemetry %d B over %d ticks" % (
        res["still_running"], res["segment"], res["progress"], res["tx_bytes"], ticks))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ticks", type=int, default=10000)
    ap.add_argument("--python", default="micropython", choices=["micropython", "cpython"])
    ap.add_argument("--heap", default=None, help="MicroPython heap (-X heapsize), e.g. 128k; default: every "
                    "board file's declared HIL heap, plus 4M as the baseline")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from hil.firmware_runner import board_heap, find_micropython, parse_heap

    if args.python == "cpython":
        src = Path(tempfile.mkdtemp(prefix="tailbot-bench-"))
        try:
            shutil.copytree(ROOT / "firmware", src, dirs_exist_ok=True)
            shutil.copytree(ROOT / "protocol", src / "protocol")
            res = _run([sys.executable], src, args.ticks, mpy=False)
        finally:
            shutil.rmtree(src, ignore_errors=True)
        if isinstance(res, str):
            print(res, file=sys.stderr)
            return 1
        _report("cpython (no heap limit)", res, args.ticks)
        return 0
    from groundstation.fleet.firmware_build import cached_build

    exe = find_micropython() or "micropython"
    build = cached_build()
    if args.heap:
        try:
            parse_heap(args.heap)
        except ValueError as exc:
            print(f"bench/firmware.py: --heap: {exc}", file=sys.stderr)
            return 2
    print("firmware tick under micropython (.mpy build), %d ticks of a running script (line + wind), 100 Hz "
          "lockstep" % args.ticks)
    # The bench harness (its own code, histograms and fake ground station) lives in the same heap as
    # the firmware: it is measured in the 4M baseline run and added on top of the board's heap, so
    # the firmware gets the board's heap, as it does in the HIL.
    base = _run([exe, "-X", "heapsize=4M"], build, args.ticks)
    if isinstance(base, str):
        print(f"== baseline 4M: FAILED: {base}")
        return 1
    extra = -(-base["bench_live"] // 4096) * 4096
    heap = args.heap or board_heap("sim")
    label = "--heap" if args.heap else "board sim (HIL)"
    failed = False
    res = _run([exe, "-X", f"heapsize={parse_heap(heap) + extra}"], build, args.ticks)
    if isinstance(res, str):
        print(f"== {label}, heap {heap} (+{extra // 1024}k for the bench harness): FAILED: {res}")
        failed = True
    else:
        _report(f"{label}, heap {heap} (+{extra // 1024}k for the bench harness)", res, args.ticks)
    _report("baseline: the HIL's old heap, 4M", base, args.ticks)
    _sim_link_figures()
    return 1 if failed else 0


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

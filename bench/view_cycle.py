"""The live view's cost to the control loop: cycle time with the view off, a browser attached, and
only a stalled client (WebSocket open, never read), measured in one `tailbot sim` run.

The phases take turns every PHASE s of simulated time within the same run (same process, same rig;
each round of three in a seeded random order, so no phase always follows another):
  off      - the view's observer is out of the loop (nothing built or sent); the page's socket closed
  browser  - observer in, headless Chromium's live page connected (10 Hz snapshots, SVG redraws)
  stalled  - observer in, the page's socket closed; one client that completed the WebSocket
             handshake and never reads (its socket buffers full) stays connected throughout
The page stays loaded in Chromium all along (its socket is closed/reopened from JS); the first
SETTLE s of each phase are dropped. Prints, per phase, the
median and p95 of the full cycle (lockstep physics + firmware + ground station) and of the ground
station's own part (the cycle minus the clock's advance), with ratios against `off`.

    .venv/bin/python bench/view_cycle.py [--scenario paper_fig3_9] [--phase 3]
"""

from __future__ import annotations

import argparse
import base64
import os
import random
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from groundstation.scenario import load_scenario  # noqa: E402
from groundstation.view.options import ViewOptions  # noqa: E402
from hil.simrun import SimOptions, run_scenario  # noqa: E402

PHASES = ("off", "browser", "stalled")
SETTLE = 0.3


def stalled_client(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port))
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    return s


def chromium():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    o = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,900"):
        o.add_argument(a)
    o.binary_location = "/usr/bin/chromium"
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=o)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper_fig3_9")
    ap.add_argument("--phase", type=float, default=1.5, help="simulated seconds per phase (default 1.5)")
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    drv = chromium()
    samples: dict[str, list[tuple[float, float]]] = {p: [] for p in PHASES}
    obs_time: dict[str, list[float]] = {p: [] for p in PHASES}
    want = {"phase": "off", "url": None}
    state = {"adv": 0.0}
    stop = threading.Event()

    rng = random.Random(1)
    order: list[str] = []
    for _ in range(2000):
        rnd = list(PHASES)
        rng.shuffle(rnd)
        order += rnd

    def phase_at(t: float) -> tuple[str, float]:
        k = int(t // args.phase)
        return order[k % len(order)], t - k * args.phase

    def driver_thread() -> None:                 # selenium never runs in the loop's thread
        loaded, connected = False, True
        while not stop.is_set():
            if not loaded and want["url"]:
                drv.get(want["url"])
                loaded = True
            if loaded:
                on = want["phase"] == "browser"
                if on != connected:
                    drv.execute_script("if (arguments[0]) { if (!view.ws || view.ws.readyState > 1) connect(); }"
                                       " else if (view.ws) { view.ws.close(); }", on)
                    connected = on
            time.sleep(0.02)

    def on_runtime(runtime, orch) -> None:
        view_obs = runtime.observers[0]           # the LiveView's observer (simrun attaches it first)
        srv = view_obs.__self__.server

        def live_obs(rt, now) -> None:            # the observer, timed: the view's own time in the loop
            t0 = time.perf_counter()
            view_obs(rt, now)
            obs_time[want["phase"]].append(time.perf_counter() - t0)
        runtime.observers[0] = live_obs
        want["url"] = srv.control_url()
        state["stalled"] = stalled_client(srv.port)
        adv = runtime.clock.advance

        def timed_advance(dt: float) -> float:
            t0 = time.perf_counter()
            r = adv(dt)
            state["adv"] += time.perf_counter() - t0
            return r
        runtime.clock.advance = timed_advance
        cyc = runtime.cycle

        def timed_cycle() -> None:
            t = runtime.clock.now()
            ph, into = phase_at(t)
            want["phase"] = ph
            if ph == "off" and live_obs in runtime.observers:
                runtime.observers.remove(live_obs)
            elif ph != "off" and live_obs not in runtime.observers:
                runtime.observers.insert(0, live_obs)
            state["adv"] = 0.0
            t0 = time.perf_counter()
            cyc()
            dt = time.perf_counter() - t0
            if into >= SETTLE and into < args.phase - 0.05:
                samples[ph].append((dt, dt - state["adv"]))
        runtime.cycle = timed_cycle

    th = threading.Thread(target=driver_thread, daemon=True)
    th.start()
    with tempfile.TemporaryDirectory() as tmp:
        opts = SimOptions(out=str(Path(tmp) / "run"), progress=False, view=ViewOptions(port=0))
        t0 = time.perf_counter()
        res = run_scenario(sc, opts, on_runtime=on_runtime)
        wall = time.perf_counter() - t0
    stop.set()
    th.join(5)
    drv.quit()
    print(f"== live view cost to the loop: {args.scenario}, one run, {res['sim_time_s']} s sim, {wall:.1f} s wall, "
          f"phases of {args.phase} s sim, {'/'.join(PHASES)} in seeded random rounds (first {SETTLE} s of each dropped)")
    base = {}
    print(f"{'phase':<8} {'cycles':>7} {'cycle median':>13} {'p95':>9} {'ratio':>7} {'gs median':>10} {'ratio':>7}")
    for ph in PHASES:
        full = [a for a, _ in samples[ph]]
        gs = [b for _, b in samples[ph]]
        if not full:
            print(f"{ph:<8} no samples")
            continue
        med, p95, gmed = statistics.median(full), sorted(full)[int(0.95 * (len(full) - 1))], statistics.median(gs)
        base.setdefault("full", med)
        base.setdefault("gs", gmed)
        print(f"{ph:<8} {len(full):>7} {med * 1000:>10.2f} ms {p95 * 1000:>6.2f} ms {med / base['full']:>7.3f} "
              f"{gmed * 1000:>7.3f} ms {gmed / base['gs']:>7.3f}")
    print("the view's own time in the loop thread (observer: snapshot build at <= 10 Hz + hand-over):")
    for ph in PHASES[1:]:
        ob = obs_time[ph]
        cyc = [a for a, _ in samples[ph]]
        if ob and cyc:
            print(f"  {ph:<8} mean {statistics.fmean(ob) * 1000:.3f} ms per cycle = "
                  f"{100 * statistics.fmean(ob) / statistics.fmean(cyc):.2f} % of the mean cycle "
                  f"({statistics.fmean(cyc) * 1000:.2f} ms); max {max(ob) * 1000:.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())

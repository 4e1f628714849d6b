"""How long the pre-arm checks take against `tailbot sim serve` (the issue's budget: <= 5 s).

Prints, for each scenario, the first preflight of the process (it also builds the tag detector), then
the medians over N more preflights in this process of (a) the baseline every
lab run pays anyway: opening the links, hearing every car and opening the camera to its first frame,
and (b) the whole preflight (the same, plus every check), and the ratio b / a, all measured in the
same run against the same server.

    .venv/bin/python bench/preflight.py [--runs 3] [--scenario paper_fig3_9 --scenario paper_split]
"""

from __future__ import annotations

import argparse
import json
import os
import selectors
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.commands.preflight import open_camera, warm_up  # noqa: E402
from groundstation.fleet.link import CarLink  # noqa: E402
from groundstation.fleet.loop import Fleet  # noqa: E402
from groundstation.preflight import preflight, run_plan, wait_heard  # noqa: E402
from groundstation.runtime import WallClock  # noqa: E402
from groundstation.scenario import load_scenario  # noqa: E402


def serve(scenario: str, port: int) -> tuple[subprocess.Popen, dict]:
    proc = subprocess.Popen([sys.executable, "-m", "groundstation.cli", "sim", "serve", scenario, "--base-port",
                             str(port)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            start_new_session=True)
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if sel.select(timeout=0.5):
            return proc, json.loads(proc.stdout.readline())
    raise RuntimeError("sim serve printed no ready line")


def once(scenario: str, ready: dict, checks: bool) -> tuple[float, list[str]]:
    sc = load_scenario(scenario)
    clock = WallClock()
    t0 = time.monotonic()
    links = {c: CarLink.open(c, u, sysid=None) for c, u in ready["links"].items()}
    poses = None
    try:
        fleet = Fleet(links)
        wait_heard(fleet, clock.now, 15)
        poses, meter = open_camera(sc, ready["source"], "aruco", clock.now)
        if not checks:
            poses.wait_first_frame(10)
            return time.monotonic() - t0, []
        cl = preflight(sc, fleet, ready["links"], poses, meter, clock.now, run_plan(sc, False), records=ROOT,
                       max_time=1800, started=t0)
        return cl.time_s, [f"{r.name} {r.subject}: {r.measured}" for r in cl.failures]
    finally:
        if poses is not None:
            poses.close()
        for k in links.values():
            k.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--scenario", action="append", default=None)
    ap.add_argument("--base-port", type=int, default=15760)
    args = ap.parse_args()
    warm_up()                      # module loading (OpenCV, the dialect) is not timed
    for k, scenario in enumerate(args.scenario or ["paper_fig3_9", "paper_split"]):
        proc, ready = serve(scenario, args.base_port + 100 * k)
        try:
            cold = once(scenario, ready, True)[0]          # the first in a process also builds the detector
            base = [once(scenario, ready, False)[0] for _ in range(args.runs)]
            full = [once(scenario, ready, True) for _ in range(args.runs)]
        finally:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(30)
        b, f = statistics.median(base), statistics.median(t for t, _ in full)
        print(f"{scenario}: first preflight in the process {cold:.2f} s; connect + camera {b:.2f} s, preflight {f:.2f} s (median of {args.runs}; "
              f"failed checks: {[x for _, fails in full for x in fails] or 'none'}), ratio {f / b:.2f}; "
              f"runs {[round(t, 2) for t, _ in full]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Soak of the lab path: a scenario run again and again through `tailbot sim serve` + `tailbot run`.

Issue 30, item 5: paper_fig4_6 (seven objects, two cars, docking) for 60 minutes with the HIL's link
faults on; every run must end in success or a clean stop (every car's stop acknowledged), no record
may be lost (run.tlog parses to its end, events.jsonl ends with `finished`, summary.json agrees),
the ground station's peak RSS must stay within 10 % of the first run's, each car's firmware heap peak
(its live heap after a collection, the largest since boot, which the firmware reports every 10 s and
the ground station records as `heap` events) within 2 kB of the first run's, and the GCS heartbeat gap
below the cars' failsafe. Each run gets a fresh server (a fresh world: the objects of a finished run
lie at their goals; fresh firmware: its peak is the run's).

    .venv/bin/python bench/soak.py --minutes 60                       # the soak
    .venv/bin/python bench/soak.py --runs 1 --scenario paper_split    # a short variant

Prints one line per run and a JSON summary (`--json`); exit 1 when a run broke a rule.
"""

from __future__ import annotations

import argparse
import json
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

DEFAULT_FAULTS = ("--link-loss", "0.02", "--link-duplicate", "0.01")
RSS_TOLERANCE = 0.10
HEAP_TOLERANCE = 2048          # bytes: a firmware heap peak this much above the first run's is a leak


def start_server(scenario: str, extra: list[str]) -> tuple[subprocess.Popen, dict[str, Any]]:
    """`tailbot sim serve` on OS-chosen ports; its ready line (links, source)."""
    cmd = [sys.executable, "-m", "groundstation.cli", "sim", "serve", scenario, "--base-port", "0", *extra]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    sel = selectors.DefaultSelector()
    assert proc.stdout is not None
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError("sim serve exited: " + (proc.stderr.read() if proc.stderr else "")[-800:])
        if sel.select(timeout=0.5):
            return proc, json.loads(proc.stdout.readline())
    stop_server(proc)
    raise RuntimeError("sim serve printed no ready line within 60 s")


def stop_server(proc: subprocess.Popen) -> tuple[int, str]:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        rc = proc.wait(20)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        rc = proc.wait(5)
    return rc, proc.stderr.read() if proc.stderr else ""


def run_once(scenario: str, ready: dict[str, Any], out: Path, max_time: float) -> dict[str, Any]:
    """`tailbot run` against the server; its exit code, wall time and peak RSS (kB, from wait4)."""
    cmd = [sys.executable, "-m", "groundstation.cli", "run", scenario, "--source", ready["source"], "--no-sign",
           "--out", str(out), "--json", "--max-time", str(max_time)]
    for car, url in ready["links"].items():
        cmd += ["--link", f"{car}={url}"]
    t0 = time.monotonic()
    with open(out.parent / f"{out.name}.stderr", "w") as err, open(out.parent / f"{out.name}.stdout", "w") as so:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=so, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
    return {"rc": proc.returncode, "wall_s": round(time.monotonic() - t0, 1), "rss_kb": int(usage.ru_maxrss)}


def check_records(folder: Path, radius: dict[str, float] | None = None) -> dict[str, Any]:
    """What the run's records say, and whether any is incomplete (`lost` names what is missing);
    `radius`: goal radius per object's nearest goal is not known here, so an object counts as
    delivered when its goal error is within the largest goal radius (default 0.3 m)."""
    from groundstation.fleet.records import read_events
    from groundstation.fleet.tlog import heartbeat_gaps, read_tlog

    within = max((radius or {}).values(), default=0.3)

    lost: list[str] = []
    summary: dict[str, Any] = {}
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        lost.append(f"summary.json ({exc})")
    events = read_events(folder / "events.jsonl") if (folder / "events.jsonl").exists() else []
    # after `finished` only the end's own records may follow: the disarm of a run the executive ended
    # (disarm_all, the cars' acknowledgements and last statuses), the last poses
    tail_ok = ("finished", "poses", "stop_acknowledged", "disarm_all", "statustext", "script_status", "heap", "hall")
    done = [i for i, e in enumerate(events) if e["kind"] == "finished"]
    if not done or any(e["kind"] not in tail_ok for e in events[done[-1]:]):
        lost.append("events.jsonl does not end with `finished`")
    msgs = read_tlog(folder / "run.tlog") if (folder / "run.tlog").exists() else []
    bad = sum(1 for _, m in msgs if m.get_type() == "BAD_DATA")
    if not msgs:
        lost.append("run.tlog is empty")
    elif bad:
        lost.append(f"run.tlog has {bad} unparsable frames")
    if summary and summary.get("packets") is not None and msgs and summary["packets"] != len(msgs):
        lost.append(f"run.tlog holds {len(msgs)} frames, summary.json counted {summary['packets']}")
    gaps = heartbeat_gaps(msgs)
    heap: dict[str, int] = {}
    for e in events:
        if e["kind"] == "heap" and e.get("car"):
            heap[e["car"]] = max(heap.get(e["car"], 0), int(e["peak"]))
    acked = summary.get("stop_acknowledged") or {}
    clean = bool(summary.get("success")) or (bool(acked) and all(acked.values()))
    return {"success": bool(summary.get("success")), "reason": summary.get("reason", ""),
            "stopped_by": summary.get("stopped_by"), "clean": clean, "lost": lost,
            "recoveries": summary.get("recoveries"), "replans": summary.get("replans"),
            "hb_max_gap_s": max((g["max_gap_s"] for g in gaps.values()), default=None), "heap_peak": heap,
            "delivered": sum(1 for e in (summary.get("goal_errors") or {}).values() if e is not None and e <= within)}


def verdict(runs: list[dict[str, Any]]) -> list[str]:
    """The soak's rules broken, in words (empty: all kept)."""
    bad: list[str] = []
    rss0 = runs[0]["rss_kb"] if runs else 0
    for i, r in enumerate(runs, 1):
        if not r["clean"]:
            bad.append(f"run {i}: neither success nor a clean stop ({r['reason']})")
        if r["lost"]:
            bad.append(f"run {i}: records lost: {'; '.join(r['lost'])}")
        if rss0 and abs(r["rss_kb"] - rss0) > RSS_TOLERANCE * rss0:
            bad.append(f"run {i}: ground-station RSS {r['rss_kb']} kB is not within 10 % of the first run's {rss0} kB")
        for car, peak in r.get("heap_peak", {}).items():
            first = runs[0].get("heap_peak", {}).get(car)
            if first is not None and peak > first + HEAP_TOLERANCE:
                bad.append(f"run {i}: {car}'s firmware heap peak {peak} B is over 2 kB above the first run's {first} B")
        if r["hb_max_gap_s"] is not None and r["hb_max_gap_s"] > 0.5:
            bad.append(f"run {i}: GCS heartbeat gap {r['hb_max_gap_s']} s > 0.5 s")
    return bad


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper_fig4_6")
    ap.add_argument("--minutes", type=float, default=60.0, help="keep starting runs until this much wall time passed")
    ap.add_argument("--runs", type=int, default=0, help="at most this many runs (0: as many as fit)")
    ap.add_argument("--max-time", type=float, default=900.0, help="each run's wall-clock budget (s)")
    ap.add_argument("--out", default=None, help="folder for the runs (default runs/soak-<time>)")
    ap.add_argument("--faults", default=" ".join(DEFAULT_FAULTS),
                    help=f"sim serve fault flags (default {' '.join(DEFAULT_FAULTS)!r}; '' for none)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    out = Path(a.out or ROOT / "runs" / time.strftime("soak-%Y%m%d-%H%M%S"))
    out.mkdir(parents=True, exist_ok=False)
    from groundstation.scenario import load_scenario

    radius = {g.id: g.radius for g in load_scenario(a.scenario).goals}
    t_end = time.monotonic() + a.minutes * 60
    runs: list[dict[str, Any]] = []
    while (a.runs <= 0 or len(runs) < a.runs) and (time.monotonic() < t_end or not runs):
        k = len(runs) + 1
        proc, ready = start_server(a.scenario, a.faults.split())
        try:
            r = run_once(a.scenario, ready, out / f"run{k:03d}", a.max_time)
        finally:
            src, serr = stop_server(proc)
        (out / f"run{k:03d}.serve.stderr").write_text(serr)
        r |= check_records(out / f"run{k:03d}", radius)
        r["serve_rc"] = src
        r["rtf"] = next((json.loads(x[x.index("{"):]).get("rtf") for x in reversed(serr.splitlines())
                         if '"event": "rtf"' in x), None)
        runs.append(r)
        print(f"run {k}: rc {r['rc']}, {r['wall_s']} s, {'success' if r['success'] else r['stopped_by'] or 'failed'}"
              f", {r['delivered']} delivered, recoveries {r['recoveries']}, replans {r['replans']}, "
              f"RSS {r['rss_kb']} kB, heap peak {' '.join(f'{c} {v} B' for c, v in sorted(r['heap_peak'].items()))}"
              f", heartbeat gap {r['hb_max_gap_s']} s, rtf {r['rtf']}, records {'LOST' if r['lost'] else 'complete'}"
              f"{', LOST ' + '; '.join(r['lost']) if r['lost'] else ''}", file=sys.stderr, flush=True)
    bad = verdict(runs)
    doc = {"scenario": a.scenario, "runs": runs, "broken": bad, "ok": not bad}
    (out / "soak.json").write_text(json.dumps(doc, indent=2) + "\n")
    if a.json:
        print(json.dumps(doc))
    for line in bad:
        print(f"soak: {line}", file=sys.stderr)
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())

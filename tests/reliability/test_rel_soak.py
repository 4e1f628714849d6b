"""bench/soak.py: its record checks and rules (fast), and its short variant through the lab path (slow)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _soak():
    spec = importlib.util.spec_from_file_location("soak", ROOT / "bench" / "soak.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _folder(tmp_path: Path, finished: bool = True) -> Path:
    from pymavlink.dialects.v20 import common as mav

    from groundstation.fleet.records import RunRecorder

    folder = tmp_path / ("done" if finished else "torn")
    folder.mkdir()
    m = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    with RunRecorder(folder) as rec:
        for i in range(20):
            for link in (0, 1):
                rec.packet(i * 0.2, m.heartbeat_encode(6, 8, 0, 0, 4).pack(m), link)
        rec.event(1.0, "dispatch", car="r1")
        rec.event(2.0, "heap", car="r1", live=90_000, peak=91_000, free=30_000)
        rec.event(3.0, "heap", car="r1", live=90_500, peak=92_000, free=29_500)
        if finished:
            rec.event(4.0, "finished", success=True, reason="goal formula satisfied")
            rec.event(4.1, "disarm_all", car="*", reason="x")          # the end's own records may follow
            rec.event(4.2, "stop_acknowledged", acked="r1", unacked="", cars={"r1": True}, how="disarm")
        rec.summary({"success": finished, "reason": "x", "stop_acknowledged": {}, "goal_errors": {"o1": 0.1},
                     "recoveries": 0, "replans": 0})
    return folder


def test_records_complete_and_lost(tmp_path: Path) -> None:
    soak = _soak()
    ok = soak.check_records(_folder(tmp_path))
    assert ok["lost"] == [] and ok["clean"] and ok["delivered"] == 1 and ok["hb_max_gap_s"] == 0.2
    assert ok["heap_peak"] == {"r1": 92_000}                       # the largest the firmware reported
    torn = soak.check_records(_folder(tmp_path, finished=False))
    assert "events.jsonl does not end with `finished`" in torn["lost"] and not torn["clean"]


def test_rules() -> None:
    soak = _soak()
    base = {"clean": True, "lost": [], "rss_kb": 100_000, "hb_max_gap_s": 0.3, "reason": ""}
    assert soak.verdict([base, dict(base, rss_kb=109_000)]) == []
    bad = soak.verdict([base, dict(base, rss_kb=111_000), dict(base, clean=False, reason="budget"),
                        dict(base, hb_max_gap_s=0.9)])
    assert len(bad) == 3 and "RSS" in bad[0] and "clean stop" in bad[1] and "heartbeat gap" in bad[2]
    heap = dict(base, heap_peak={"r1": 90_000, "r2": 91_000})
    assert soak.verdict([heap, dict(heap, heap_peak={"r1": 92_000, "r2": 91_500})]) == []
    leak = soak.verdict([heap, dict(heap, heap_peak={"r1": 92_100, "r2": 91_000})])
    assert len(leak) == 1 and "r1's firmware heap peak 92100 B" in leak[0]


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_short_soak_with_link_faults(tmp_path: Path, micropython: str) -> None:
    """One paper_split run through sim serve + run with the HIL's link faults on (the soak's rules)."""
    soak = _soak()
    rc = soak.main(["--scenario", "paper_split", "--runs", "1", "--minutes", "0", "--max-time", "500",
                    "--out", str(tmp_path / "soak")])
    doc = json.loads((tmp_path / "soak" / "soak.json").read_text())
    assert rc == 0 and doc["ok"], doc

"""A scenario without tags, markers or [camera] runs with the camera on; never a silent idle run."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.lab.test_lab_bad_input import TAGLESS

ROOT = Path(__file__).resolve().parents[2]


def _sim(*args: str) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "-m", "groundstation.cli", "sim", *args, "--json"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    return res, time.monotonic() - t0


@pytest.mark.timeout(300)
def test_tagless_scenario_gets_tags_and_succeeds(tmp_path: Path, micropython: str) -> None:
    f = tmp_path / "tagless.toml"
    f.write_text(TAGLESS)
    res, _ = _sim(str(f), "--out", str(tmp_path / "run"))
    doc = json.loads(res.stdout)
    assert res.returncode == 0 and doc["success"], res.stderr[-1500:]
    assert "assigned from the HIL's free ranges" in res.stderr
    assigned = doc["tags_assigned"]
    assert set(assigned["tags"]) == {"r1", "o1"} and len(assigned["markers"]) == 4
    assert 20 <= assigned["tags"]["r1"]["id"] < 40 and 40 <= assigned["tags"]["o1"]["id"] < 100
    ev = [json.loads(x) for x in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
    assert any(e["kind"] == "tags_assigned" for e in ev)
    poses = [e for e in ev if e["kind"] == "poses"]
    assert poses and all(e["entities"] for e in poses), "a poses record without any entity"
    assert all(set(e["captured"]) == set(e["entities"]) for e in poses)


@pytest.mark.timeout(300)
def test_entities_never_seen_stop_the_run_with_the_reason(tmp_path: Path, micropython: str) -> None:
    res, wall = _sim("paper_fig3_9", "--camera-dropout", "0:1000", "--out", str(tmp_path / "run"))
    doc = json.loads(res.stdout)
    assert res.returncode == 1 and doc["stopped_by"] == "never_seen", doc
    assert "was never tracked in the first 10 s" in doc["reason"] and "r1" in doc["reason"]
    assert doc["sim_time_s"] < 13.0
    print(f"never-seen stop after {doc['sim_time_s']} s sim, {wall:.1f} s wall")

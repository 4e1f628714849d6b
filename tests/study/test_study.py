"""`tailbot study`: declarative cells, determinism across backends, resume, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from groundstation.errors import BadInput
from hil.study.engine import run_study
from hil.study.spec import load_study, parse_study

ROOT = Path(__file__).resolve().parents[2]

SMALL = """schema = 1
name = "small"
scenario = "paper_fig3_9"
trials = 2
seed = 3
max_time = 14
[[axis.planner]]
label = "simple"
variant = "simple"
[[axis.planner]]
label = "adjustable"
variant = "adjustable"
[[axis.mix]]
label = "U2-only"
primitives = ["U2"]
preferences = { time = 0.0003, safety = 0.0 }
"""

FIELDS = ("cell", "trial", "seed", "success", "final", "error", "time_s", "primitives", "collision", "arrived")


def _norm(records: list[dict]) -> list[tuple]:
    return [tuple(json.dumps(r.get(k)) for k in FIELDS) for r in records]


def test_shipped_studies_parse() -> None:
    s = load_study("fig3_14")
    assert len(s.cells) == 12 and s.cells[0].label == "simple / U0-only" and s.cells[0].primitives == ("U0",)
    f = load_study("fig3_15")
    assert [c.label for c in f.cells] == ["Path-1", "Path-2", "Path-3"]
    assert f.cells[0].reference["collision_rate"] == 0.4


@pytest.mark.parametrize(("text", "words"), [
    ("name='x'\nscenario='paper_fig3_9'\n[[axis.a]]\nlabel='l'\nvariant='fast'\n", "variant"),
    ("name='x'\nscenario='paper_fig3_9'\n[[axis.a]]\nlabel='l'\npreferences={time=-1}\n", "time must be"),
    ("name='x'\nscenario='paper_fig3_9'\ntrials=0\n[[axis.a]]\nlabel='l'\n", "trials"),
    ("name='x'\nscenario='paper_fig3_9'\n[[axis.a]]\nvariant='simple'\n", "label"),
    ("name='x'\nscenario='paper_fig3_9'\n", "axis"),
    ("name='x'\nscenario='paper_fig3_9'\ncolour=1\n[[axis.a]]\nlabel='l'\n", "colour"),
])
def test_bad_study_files_name_the_key(text: str, words: str) -> None:
    import tomllib

    with pytest.raises(BadInput, match=words):
        parse_study(tomllib.loads(text), "s.toml")


@pytest.mark.timeout(900)
def test_same_trials_on_every_backend(tmp_path: Path, micropython: str) -> None:
    import tomllib

    from distributed import LocalCluster

    study = parse_study(tomllib.loads(SMALL), "small.toml")
    t0 = time.monotonic()
    serial = run_study(study, tmp_path / "j1", jobs=1)
    t1 = time.monotonic()
    two = run_study(study, tmp_path / "j2", jobs=2)
    t2 = time.monotonic()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = run_study(study, tmp_path / "dask", scheduler=cluster.scheduler_address)
    t3 = time.monotonic()
    print(f"4 trials: jobs 1 {t1 - t0:.1f} s, jobs 2 {t2 - t1:.1f} s, dask 2 workers {t3 - t2:.1f} s")
    assert len(serial) == 4 and all(r["ok"] for r in serial), serial
    assert _norm(serial) == _norm(two) == _norm(dask)
    assert [r["seed"] for r in serial] == [3, 4, 3, 4]            # the same seeds in every cell


def _small_study_after_one_trial(tmp_path: Path) -> tuple[list[str], Path, subprocess.Popen, float]:
    """Start `tailbot study` on SMALL in its own session and wait (up to 300 s) until one trial is recorded:
    (command, output folder, process, deadline)."""
    f = tmp_path / "small.toml"
    f.write_text(SMALL)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "groundstation.cli", "study", str(f), "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    trials = out / "trials.jsonl"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if trials.exists() and trials.read_text().count("\n") >= 1:
            break
        time.sleep(0.2)
    return cmd, out, proc, deadline


@pytest.mark.timeout(600)
def test_killed_study_resumes_without_recomputing(tmp_path: Path, micropython: str) -> None:
    cmd, out, proc, deadline = _small_study_after_one_trial(tmp_path)
    trials = out / "trials.jsonl"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(10)
    before = trials.read_text().splitlines()
    assert 1 <= len(before) < 4
    res = subprocess.run(cmd + ["--json"], cwd=ROOT, capture_output=True, text=True, timeout=400)
    assert res.returncode == 0, res.stderr[-800:]
    after = trials.read_text().splitlines()
    assert after[: len(before)] == before and len(after) == 4        # nothing recomputed, nothing lost
    assert f"{len(before)} of 4 trials already done" in res.stderr
    doc = json.loads(res.stdout)
    assert [c["trials"] for c in doc["cells"]] == [2, 2]
    for name in ("summary.md", "summary.json", "final_poses.png", "time_error.png"):
        assert (out / name).exists()


@pytest.mark.timeout(600)
def test_ctrl_c_stops_the_study_and_keeps_the_interrupted_trial_out(tmp_path: Path, micropython: str) -> None:
    """Ctrl-C during a trial ends the study (exit 130) instead of recording that trial as "interrupted by
    the operator" and starting the next; the resume then runs the interrupted trial."""
    _, out, proc, deadline = _small_study_after_one_trial(tmp_path)
    trials = out / "trials.jsonl"
    events = out / "trials" / "c00-t001" / "events.jsonl"         # the second trial, once its loop runs
    while time.monotonic() < deadline and proc.poll() is None:
        if events.exists() and '"poses"' in events.read_text():
            break
        time.sleep(0.1)
    os.kill(proc.pid, signal.SIGINT)                  # `kill -INT PID`: the run loop's operator stop catches it
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err[-800:]
    kept = [json.loads(line) for line in trials.read_text().splitlines()]
    assert 1 <= len(kept) < 4
    assert not any("interrupted" in r["reason"] for r in kept), kept
    assert f"{len(kept)} of 4 trials of small are kept" in err and "resume" in err


def test_cli_bad_values_exit_2(tmp_path: Path) -> None:
    for args, words in ((["no_such_study"], "unknown study"), (["fig3_14", "--trials", "0"], "--trials"),
                        (["fig3_14", "--jobs", "-3"], "--jobs")):
        res = subprocess.run([sys.executable, "-m", "groundstation.cli", "study", *args], cwd=ROOT,
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 2 and words in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr


@pytest.mark.parametrize("value", ["time=nan", "time=-1", "speed=1", "time=abc", ""])
def test_preferences_flag_is_validated(value: str, capsys: pytest.CaptureFixture[str]) -> None:
    from groundstation.cli import main

    for cmd in (["sim", "--no-camera"], ["plan", "single", "paper_fig3_9"]):
        assert main([*cmd, "--preferences", value]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--preferences" in err[0]


def test_preferences_reach_the_planner() -> None:
    from groundstation.scenario import load_scenario
    from groundstation.task_setup import parse_preferences, with_planner

    sc = with_planner(load_scenario("paper_fig3_9"), variant="simple",
                      preferences=parse_preferences("time=0.0003,safety=0.1"))
    assert sc.planner.variant == "simple" and sc.planner.preferences.time == 0.0003
    assert sc.planner.preferences.accuracy == pytest.approx(1 - 0.0003 - 0.1)   # the third: 1 - the others

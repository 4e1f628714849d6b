"""Run engine: resumable, parallel == serial, dask path, CLI end to end."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass

import numpy as np
import pytest

from calibration.fit import RunRecord
from calibration.model_executor import ModelExecutor
from calibration.primitives_cli import register
from calibration.runner import run_campaign, run_file_for, run_seed
from groundstation.errors import BadInput
from groundstation.planning.model_file import read_model_file as load_model

MEAN = (26.9, 5.23, 4.899)
COV = ((5.1673, 1.6611, 0.2215), (1.6611, 1.4337, 0.1414), (0.2215, 0.1414, 0.0183))
EXEC = ModelExecutor("U1", MEAN, COV, failure_rate=0.1)


@dataclass(frozen=True)
class Interrupting:
    """Raises KeyboardInterrupt (what Ctrl-C does) when it reaches run `at`."""

    at: int

    def __call__(self, i: int, seed: int) -> RunRecord:
        if i == self.at:
            raise KeyboardInterrupt
        return EXEC(i, seed)


@dataclass(frozen=True)
class Crashing:
    def __call__(self, i: int, seed: int) -> RunRecord:
        if i % 3 == 0:
            raise RuntimeError("physics exploded")
        return EXEC(i, seed)


def _run(tmp_path, name="runs.jsonl", n=12, **kw):
    return run_campaign(EXEC, n, tmp_path / name, primitive="U1", base_seed=7, executor_name="model", **kw)


def test_seeds_are_distinct_and_reproducible():
    seeds = [run_seed(7, i) for i in range(1000)]
    assert len(set(seeds)) == 1000 and seeds == [run_seed(7, i) for i in range(1000)]
    assert run_seed(8, 0) != run_seed(7, 0)


def test_resume_after_interrupt_total_n_no_duplicates(tmp_path):
    full = _run(tmp_path, "full.jsonl")
    part = _run(tmp_path, stop_after=5)
    assert part.executed == 5 and len(part.records) == 5
    rest = _run(tmp_path)
    assert rest.resumed == 5 and rest.executed == 7 and len(rest.records) == 12
    lines = [json.loads(x) for x in (tmp_path / "runs.jsonl").read_text().splitlines()[1:]]
    assert sorted(r["run"] for r in lines) == list(range(12))
    assert len({r["seed"] for r in lines}) == 12
    assert rest.records == full.records
    again = _run(tmp_path)                          # nothing left to do
    assert again.executed == 0 and again.records == full.records


def test_ctrl_c_keeps_finished_runs(tmp_path):
    rf = tmp_path / "runs.jsonl"
    with pytest.raises(KeyboardInterrupt):
        run_campaign(Interrupting(4), 10, rf, primitive="U1", base_seed=7, executor_name="model")
    assert len(rf.read_text().splitlines()) == 1 + 4
    done = run_campaign(EXEC, 10, rf, primitive="U1", base_seed=7, executor_name="model")
    assert done.resumed == 4 and done.executed == 6 and [r.run_index for r in done.records] == list(range(10))


def test_cut_off_last_line_is_rerun_and_mismatch_is_refused(tmp_path):
    _run(tmp_path, stop_after=3)
    rf = tmp_path / "runs.jsonl"
    rf.write_text(rf.read_text() + '{"run": 3, "seed": 12')      # killed mid-write
    res = _run(tmp_path)
    assert res.resumed == 3 and len(res.records) == 12
    text = rf.read_text()
    assert "\x00" not in text and len(text.splitlines()) == 13
    assert [json.loads(x)["run"] for x in text.splitlines()[1:]] == list(range(12))
    rf.write_text(text.rstrip("\n"))                      # a complete last line without its newline
    assert _run(tmp_path, n=13).resumed == 12 and len(rf.read_text().splitlines()) == 14
    with pytest.raises(BadInput, match="base_seed"):
        run_campaign(EXEC, 12, rf, primitive="U1", base_seed=8, executor_name="model")
    with pytest.raises(BadInput, match="primitive"):
        run_campaign(EXEC, 12, rf, primitive="U2", base_seed=7, executor_name="model")


def test_parallel_equals_serial(tmp_path):
    serial = _run(tmp_path, "s.jsonl", n=16, jobs=1)
    par = _run(tmp_path, "p.jsonl", n=16, jobs=2)
    assert par.records == serial.records
    assert sum(not r.ok for r in serial.records) >= 1        # failure_rate 0.1 exercised


def test_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        addr = cluster.scheduler_address
        assert addr.startswith("tcp://127.0.0.1:")
        res = _run(tmp_path, "d.jsonl", n=10, scheduler=addr)
    assert res.records == _run(tmp_path, "s.jsonl", n=10).records


def test_unreachable_scheduler(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr("calibration.runner.DASK_CONNECT_TIMEOUT_S", 0.5)
    with pytest.raises(BadInput, match="dask scheduler"):
        run_campaign(EXEC, 2, tmp_path / "x.jsonl", primitive="U1", scheduler="tcp://127.0.0.1:1")


def test_executor_crash_is_a_rejected_run(tmp_path):
    res = run_campaign(Crashing(), 6, tmp_path / "c.jsonl", primitive="U1", executor_name="crash")
    bad = [r for r in res.records if not r.ok]
    assert [r.run_index for r in bad] == [0, 3] and "physics exploded" in bad[0].reason


def _cli(argv):
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_primitives_end_to_end(tmp_path, capsys):
    src = tmp_path / "truth.json"
    src.write_text(json.dumps({"schema": 1, "primitives": {"U1": {
        "kind": "gaussian", "mean": list(MEAN), "cov": [list(r) for r in COV],
        "robot_end": {"mean": [60, 0, 0], "cov": [[3, 0, 0], [0, 0.1, 0], [0, 0, 0]]}, "samples": 20}}}))
    out = tmp_path / "lab.json"
    argv = ["primitives", "--primitive", "U1", "--runs", "400", "--executor", "model", "--model", str(src),
            "--out", str(out), "--jobs", "1", "--json"]
    assert _cli(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["used"] == 400 and doc["rejected"] == 0
    m = load_model(out)
    u1 = m.primitives["U1"]
    assert u1.samples == 400
    assert np.allclose(u1.displacement.mean, MEAN, atol=4 * np.sqrt(np.diag(COV) / 400).max() + 0.05)
    assert u1.extra["speed"] == 0.4                          # planner parameters kept from the paper base
    assert set(m.primitives) >= {"U0", "U1", "U2"}
    assert run_file_for(out, "U1", 1).exists()
    # pooling the same runs again would double count them
    with pytest.raises(BadInput, match="twice"):
        _cli(argv + ["--merge", "pool"])
    assert _cli(argv[:-1] + ["--seed", "2", "--runs", "50", "--merge", "pool"]) == 0
    assert load_model(out).primitives["U1"].samples == 450


def test_cli_bad_inputs(tmp_path):
    out = str(tmp_path / "m.json")
    with pytest.raises(BadInput, match="--runs"):
        _cli(["primitives", "--primitive", "U1", "--runs", "0", "--executor", "model", "--out", out])
    with pytest.raises(BadInput, match="lab"):
        _cli(["primitives", "--primitive", "U1", "--link", "r1=udp:1", "--out", out])
    with pytest.raises(BadInput, match="unknown --executor"):
        _cli(["primitives", "--primitive", "U1", "--executor", "nope", "--out", out])
    with pytest.raises(BadInput, match="no gaussian entry"):
        _cli(["primitives", "--primitive", "U9", "--executor", "model", "--out", out])


def test_world_executor_u1_u2_parallel_equals_serial(tmp_path):
    pytest.importorskip("hil.world")
    from calibration.fit import fit_primitive
    from calibration.runner import EXECUTORS, ExecutorOptions

    for prim, n in (("U2", 4), ("U1", 2)):
        ex = EXECUTORS["world"](ExecutorOptions(prim))
        s = run_campaign(ex, n, tmp_path / f"{prim}s.jsonl", primitive=prim, executor_name="world", jobs=1)
        p = run_campaign(ex, n, tmp_path / f"{prim}p.jsonl", primitive=prim, executor_name="world", jobs=2)
        assert p.records == s.records                         # the world is deterministic per seed
        assert all(r.ok for r in s.records)
        d = np.array([r.displacement for r in s.records])
        assert np.all(d[:, 0] > 0) and d[:, 0].mean() > 5     # the object is moved along +x (phi = 0)
        assert len({tuple(r) for r in d}) == n                # each seed's random tail gives a different run
        fit = fit_primitive(prim, s.records)
        assert fit.used == n and np.all(np.linalg.eigvalsh(fit.model.displacement.cov) >= -1e-9)


def test_world_executor_rejects_other_primitives():
    pytest.importorskip("hil.world")
    from calibration.runner import EXECUTORS, ExecutorOptions

    with pytest.raises(BadInput, match="world executor runs U1, U2"):
        EXECUTORS["world"](ExecutorOptions("HOOK_TOW"))


def test_two_campaigns_on_one_run_file_are_refused(tmp_path):
    from calibration.runner import RunFile

    rf = RunFile(tmp_path / "r.jsonl", {"primitive": "U1", "base_seed": 7, "executor": "model"})
    try:
        with pytest.raises(BadInput, match="another calibration campaign"):
            _run(tmp_path, "r.jsonl")
    finally:
        rf.close()
    assert len(_run(tmp_path, "r.jsonl").records) == 12


def test_interrupt_in_parallel_pool_keeps_runs_and_resumes(tmp_path):
    rf = tmp_path / "runs.jsonl"
    with pytest.raises(KeyboardInterrupt):
        run_campaign(Interrupting(6), 12, rf, primitive="U1", base_seed=7, executor_name="model", jobs=2)
    kept = len(rf.read_text().splitlines()) - 1
    assert kept <= 11
    done = run_campaign(EXEC, 12, rf, primitive="U1", base_seed=7, executor_name="model", jobs=2)
    assert done.resumed == kept and done.executed == 12 - kept
    assert done.records == _run(tmp_path, "ref.jsonl").records

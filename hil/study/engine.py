"""Running a study: every (cell, trial) once, in parallel, resumable.

Why resumable: a study is hundreds of HIL runs; each finished trial is appended (and flushed) to
`trials.jsonl`, so a killed study continues where it stopped and recomputes nothing. Trials go
through the calibration campaigns' run engine (`calibration.runner.execute_runs`: in process,
worker processes, or a dask scheduler), one engine for both; a trial that fails is recorded with its
reason, never fatal to the study. Ctrl-C stops the study (the interrupted trial is not recorded).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TextIO

from calibration.runner import Progress, execute_runs
from groundstation.errors import BadInput
from hil.study.spec import Study
from hil.study.trial import TrialExecutor, trial_seed

TRIALS_FILE = "trials.jsonl"


def with_trials(study: Study, trials: int | None) -> Study:
    return study if trials is None else dataclasses.replace(study, trials=trials)


def _key(study: Study, index: int) -> str:
    c, k = divmod(index, study.trials)
    return f"{study.cells[c].label}#{k}"


def load_done(path: Path) -> dict[str, dict[str, Any]]:
    """Finished trials by key; a torn last line (a killed writer) is ignored."""
    done: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return done
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        done[rec["key"]] = rec
    return done


def run_study(study: Study, out: Path, *, jobs: int | None = 1, scheduler: str | None = None,
              camera: bool | None = None, python: str = "micropython",
              progress: TextIO | None = None) -> list[dict[str, Any]]:
    """Run what is missing of `study` into `out`; returns every trial record, in cell and trial order."""
    out.mkdir(parents=True, exist_ok=True)
    cam = study.camera if camera is None else camera
    meta = {"study": study.name, "cells": [c.label for c in study.cells], "trials": study.trials,
            "seed": study.seed, "camera": cam}
    meta_path = out / "study.json"
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        for k in ("study", "seed", "camera"):
            if old.get(k) != meta[k]:
                raise BadInput(f"{out} holds study {old.get('study')} with {k}={old.get(k)!r}, not {meta[k]!r}; "
                               "name another --out, or rerun with the same settings to resume")
    meta_path.write_text(json.dumps(meta, indent=1))
    path = out / TRIALS_FILE
    done = load_done(path)
    n = len(study.cells) * study.trials
    todo = [(i, trial_seed(study, i % study.trials)) for i in range(n) if _key(study, i) not in done]
    if done and progress is not None:
        progress.write(f"tailbot study: resuming {study.name}: {n - len(todo)} of {n} trials already done\n")
    executor = TrialExecutor(study, str(out), camera=cam, python=python)
    bar = Progress(f"study {study.name}", n, n - len(todo), stream=progress)
    with path.open("a", encoding="utf-8") as f, _resumable(study, out, done, n, progress):
        for rec in execute_runs(executor, todo, jobs=jobs, scheduler=scheduler):
            c, k = divmod(rec.run_index, study.trials)
            doc = {"key": _key(study, rec.run_index), "cell": study.cells[c].label, "trial": k, "seed": rec.seed,
                   "ok": rec.ok, "reason": rec.reason, **rec.extra}
            if not rec.ok:                 # an executor error: recorded, the study goes on
                doc.setdefault("success", False)
            f.write(json.dumps(doc) + "\n")
            f.flush()
            os.fsync(f.fileno())
            done[doc["key"]] = doc
            bar.step()
    return [done[_key(study, i)] for i in range(n) if _key(study, i) in done]


@contextmanager
def _resumable(study: Study, out: Path, done: dict[str, dict[str, Any]], n: int,
               progress: TextIO | None) -> Iterator[None]:
    """On Ctrl-C: say how many trials are kept and how to go on, then let the interrupt end the command."""
    try:
        yield
    except KeyboardInterrupt:
        if progress is not None:
            progress.write(f"\ntailbot study: interrupted; {len(done)} of {n} trials of {study.name} are kept in "
                           f"{out / TRIALS_FILE}; run the same command again to resume\n")
        raise

"""Run engine for `tailbot calibrate primitives`: N independent runs, in parallel, resumable.

A calibration campaign executes one primitive N times from randomised initial tail
configurations (Kim 2017, §3.3.4: "we placed the robot and tail in random initial
configurations, then we executed the primitives over 20 times").  Runs are independent, so they
go to all cores (`concurrent.futures.ProcessPoolExecutor`) or to a dask.distributed scheduler.
Each finished run is appended and flushed to a JSON-lines run file beside the model file, so a
crash or Ctrl-C loses nothing and a restart only executes the missing run indices.

The executor is pluggable: any picklable callable `(run_index, seed) -> RunRecord`.  Factories are
named in the static `EXECUTOR_TABLE` (resolved on first use; `register_executor` adds one at run
time). The executors live beside their worlds: `model_executor.py` (samples a model file),
`hil/calibration_world.py`, `hil/calibration_hil.py`, `lab.py`; the command is `primitives_cli.py`.
"""

from __future__ import annotations

import fcntl
import importlib
import json
import math
import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from calibration.fit import RunRecord
from groundstation.errors import BadInput

RunExecutor = Callable[[int, int], RunRecord]
DASK_CONNECT_TIMEOUT_S = 10


@dataclass(frozen=True)
class ExecutorOptions:
    """What an executor factory may need; each factory uses the fields that apply to it."""

    primitive: str
    scenario: str | None = None          # --sim SCENARIO, or the lab's --scenario FILE
    links: tuple[str, ...] = ()          # --link ID=URL (lab runs)
    source: str | None = None            # --source camera (lab runs)
    model: str | None = None             # model executor: file or shipped name to sample from
    params: dict[str, Any] = field(default_factory=dict)


ExecutorFactory = Callable[[ExecutorOptions], RunExecutor]

# The executors, by name -> "module:attr" of their factory, resolved on first use (python-can's
# BACKENDS table, firmware/hal's backend table): no import side effects, no cycle, and the layering
# (calibration <- hil) stays visible to import-linter.
EXECUTOR_TABLE: dict[str, str] = {
    "model": "calibration.model_executor:model_factory",
    "world": "hil.calibration_world:world_factory",
    "hil": "hil.calibration_hil:hil_factory",
    "lab": "calibration.lab:lab_factory",
}


class _Executors(dict):
    """name -> factory; table entries are imported when first asked for."""

    def __getitem__(self, name: str) -> ExecutorFactory:
        v = super().__getitem__(name)
        if isinstance(v, str):
            mod, attr = v.split(":")
            v = getattr(importlib.import_module(mod), attr)
            self[name] = v
        return v

    def get(self, name: str, default: Any = None) -> Any:
        return self[name] if name in self else default


EXECUTORS: dict[str, ExecutorFactory] = _Executors(EXECUTOR_TABLE)


class CampaignStop(BadInput):
    """Raised by an executor when the campaign cannot go on (operator timeout, car lost): unlike other
    executor errors it is not recorded as a rejected run; the runs recorded so far are kept."""


def register_executor(name: str, factory: ExecutorFactory) -> None:
    """Make an executor selectable with `--executor NAME` (a lab's own executor, tests)."""
    EXECUTORS[name] = factory


def load_executor_plugins() -> None:
    """Kept for callers of the old plugin scheme: the table above is static and resolved lazily."""


def run_seed(base_seed: int, run_index: int) -> int:
    """Independent, reproducible seed per run: SeedSequence([base, index]) (no overlap between runs)."""
    return int(np.random.SeedSequence([base_seed, run_index]).generate_state(1, dtype=np.uint32)[0])


def run_file_for(out: str | Path, primitive: str, base_seed: int) -> Path:
    """MODEL.json -> MODEL.U1.s<seed>.runs.jsonl beside it (one campaign per primitive and base seed)."""
    out = Path(out)
    return out.with_name(f"{out.stem}.{primitive}.s{base_seed}.runs.jsonl")


# ------------------------------------------------------------------------------------------ run file


_OPEN_RUN_FILES: set[str] = set()


class RunFile:
    """Append-only JSON lines: a header line, then one RunRecord per finished run (flushed, fsynced)."""

    def __init__(self, path: Path, header: dict[str, Any]) -> None:
        self.path = path
        self.header = header
        self.records: dict[int, RunRecord] = {}
        path.parent.mkdir(parents=True, exist_ok=True)
        # A POSIX record lock (lockf) on the file itself: per process, so forked workers do not
        # inherit it, and it dies with the process.  All I/O goes through this one descriptor
        # (closing any other descriptor of the file would drop the lock).
        self._key = str(path.resolve())
        self._f: TextIO | None = path.open("a+", encoding="utf-8")
        try:
            if self._key in _OPEN_RUN_FILES:
                raise OSError
            fcntl.lockf(self._f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._f.close()
            self._f = None
            raise BadInput(f"{path}: another calibration campaign is writing this run file; wait for it or "
                           f"stop it (two writers would record runs twice)") from None
        _OPEN_RUN_FILES.add(self._key)
        try:
            self._f.seek(0)
            text = self._f.read()
            if text:
                self._read(text)
            else:
                self._f.write(json.dumps({"header": header}) + "\n")
                self._f.flush()
        except BaseException:
            self.close()
            raise

    def _read(self, text: str) -> None:
        lines = text.splitlines()
        try:
            got = json.loads(lines[0]).get("header")
        except (json.JSONDecodeError, AttributeError):
            got = None
        if not isinstance(got, dict):
            raise BadInput(f"{self.path}: not a tailbot run file (no header line); move it away or choose "
                           f"another --out")
        for key in ("primitive", "base_seed", "executor", "object"):
            if got.get(key) != self.header.get(key):
                raise BadInput(f"{self.path}: recorded with {key}={got.get(key)!r}, this campaign has "
                               f"{self.header.get(key)!r}; use the same options to resume, or delete the run "
                               f"file to start over")
        valid = len(lines)
        for k, line in enumerate(lines[1:], start=2):
            try:
                rec = RunRecord.from_json(json.loads(line), f"{self.path}:{k}")
            except (json.JSONDecodeError, BadInput):
                if k == len(lines):          # a run cut off mid-write by a kill: drop it, it reruns
                    valid = k - 1
                    break
                raise BadInput(f"{self.path}:{k}: corrupt run record; delete that line to resume") from None
            self.records.setdefault(rec.run_index, rec)
        assert self._f is not None
        if valid < len(lines):               # cut the partial last line off (keep is a prefix of text)
            keep = "\n".join(lines[:valid]) + "\n"
            self._f.flush()
            os.ftruncate(self._f.fileno(), len(keep.encode("utf-8")))
        elif not text.endswith("\n"):
            self._f.write("\n")
            self._f.flush()

    def append(self, rec: RunRecord) -> None:
        if self._f is None:
            raise ValueError(f"{self.path} is closed")
        self._f.write(json.dumps(rec.to_json()) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())
        self.records[rec.run_index] = rec

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
            _OPEN_RUN_FILES.discard(self._key)


# ------------------------------------------------------------------------------------------ progress


class Progress:
    """`label [#####-----] done/N runs` on stderr, redrawn in place."""

    def __init__(self, label: str, total: int, done: int = 0, stream: TextIO | None = None, width: int = 30):
        self.label, self.total, self.done, self.width = label, total, done, width
        self.stream = stream
        self.t0 = time.monotonic()
        self.start_done = done
        self.draw()

    def step(self) -> None:
        self.done += 1
        self.draw()

    def draw(self) -> None:
        if self.stream is None:
            return
        frac = self.done / self.total if self.total else 1.0
        tty = getattr(self.stream, "isatty", lambda: False)()
        tenth = int(frac * 10)
        if not tty and tenth == getattr(self, "_tenth", -1) and self.done < self.total:
            return                           # a log file gets one line per 10 %, not one per run
        self._tenth = tenth
        bar = "#" * int(round(frac * self.width))
        ran = self.done - self.start_done
        per = (time.monotonic() - self.t0) / ran if ran else 0.0
        rate = f", {per:.2f} s/run, ETA {per * (self.total - self.done):.0f} s" if ran else ""
        line = f"{self.label} [{bar:<{self.width}}] {self.done}/{self.total} runs{rate}"
        self.stream.write(f"\r{line}" if tty else line + "\n")
        if tty and self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


# ------------------------------------------------------------------------------------------ backends


def _safe_call(executor: RunExecutor, index: int, seed: int) -> RunRecord:
    """An executor crash becomes a rejected run (recorded with its reason), not a lost campaign."""
    try:
        rec = executor(index, seed)
    except CampaignStop:
        raise
    except Exception as exc:  # noqa: BLE001 - any failure of one physical/simulated run
        return RunRecord(run_index=index, seed=seed, displacement=None, ok=False,
                         reason=f"executor error: {type(exc).__name__}: {exc}")
    if rec.run_index != index or rec.seed != seed:
        raise ValueError(f"executor returned run {rec.run_index} seed {rec.seed} for run {index} seed {seed}")
    return rec


def _serial(executor: RunExecutor, todo: list[tuple[int, int]]) -> Iterator[RunRecord]:
    for index, seed in todo:
        yield _safe_call(executor, index, seed)


def _processes(executor: RunExecutor, todo: list[tuple[int, int]], jobs: int) -> Iterator[RunRecord]:
    pool = ProcessPoolExecutor(max_workers=jobs)
    pending: set[Future[RunRecord]] = set()
    try:
        pending = {pool.submit(_safe_call, executor, i, s) for i, s in todo}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                yield fut.result()
    finally:
        for fut in pending:
            fut.cancel()
        pool.shutdown(wait=not pending, cancel_futures=True)


def _dask(executor: RunExecutor, todo: list[tuple[int, int]], address: str) -> Iterator[RunRecord]:
    try:
        from distributed import Client, as_completed
    except ImportError as exc:
        raise BadInput("--scheduler needs dask.distributed: pip install 'tailbot[cluster]'") from exc
    try:
        client = Client(address, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise BadInput(f"cannot reach the dask scheduler at {address} ({exc}); start `dask scheduler` there "
                       f"or fix --scheduler") from exc
    futures = []
    try:
        idx = [i for i, _ in todo]
        seeds = [s for _, s in todo]
        futures = client.map(_safe_call, [executor] * len(todo), idx, seeds, pure=False)
        for fut in as_completed(futures, loop=client.loop):
            yield fut.result()
    finally:
        client.cancel(futures)
        client.close()


def execute_runs(executor: RunExecutor, todo: list[tuple[int, int]], *, jobs: int | None = 1,
                 scheduler: str | None = None) -> Iterator[RunRecord]:
    """Run (index, seed) pairs on the chosen backend, yielding records as they finish (any order).

    jobs: 1 = in this process, None = all cores, J = J worker processes; scheduler (a dask address)
    takes precedence.  Closing the generator cancels what has not started.
    """
    if not todo:
        return iter(())
    if scheduler:
        return _dask(executor, todo, scheduler)
    if jobs == 1 or len(todo) == 1:
        return _serial(executor, todo)
    return _processes(executor, todo, jobs or os.cpu_count() or 1)


# ------------------------------------------------------------------------------------------ campaign


@dataclass(frozen=True)
class CampaignResult:
    records: tuple[RunRecord, ...]       # all runs 0..N-1, sorted by index
    executed: int                        # run now
    resumed: int                         # taken from the run file
    wall_time_s: float
    run_file: Path


def run_campaign(executor: RunExecutor, runs: int, run_file: str | Path, *, primitive: str,
                 base_seed: int = 1, executor_name: str = "custom", jobs: int | None = 1,
                 scheduler: str | None = None, progress: TextIO | None = None,
                 stop_after: int | None = None, object_override: dict[str, Any] | None = None) -> CampaignResult:
    """Execute the missing runs of 0..runs-1 and return all of them.

    jobs: 1 = in this process, None = all cores, J = J worker processes; scheduler: a dask
    address (tcp://HOST:PORT), which takes precedence.  stop_after: stop once that many new runs
    are recorded (what a Ctrl-C does, for tests and for splitting a lab session).
    object_override: the --shape/--mass of a simulated campaign, kept in the run file's header so a
    resume with another object is refused rather than mixing two objects' runs.
    """
    if runs < 1:
        raise BadInput(f"--runs is {runs}; it must be at least 1 (the dissertation used 20)")
    if getattr(executor, "serial_only", False):
        # one physical car over one connection: runs happen one after another in this process
        if scheduler:
            raise BadInput(f"the {executor_name} executor drives one car over one link and cannot run on a dask "
                           f"scheduler; drop --scheduler")
        if jobs not in (None, 1):
            raise BadInput(f"the {executor_name} executor drives one car over one link, so its runs are sequential; "
                           f"drop --jobs {jobs} (or use --jobs 1)")
        jobs = 1
    header: dict[str, Any] = {"primitive": primitive, "base_seed": base_seed, "executor": executor_name}
    if object_override:
        header["object"] = dict(object_override)
    rf = RunFile(Path(run_file), header)
    extra = sorted(i for i in rf.records if i >= runs)
    todo = [(i, run_seed(base_seed, i)) for i in range(runs) if i not in rf.records]
    resumed = runs - len(todo)
    t0 = time.monotonic()
    bar = Progress(f"calibrate {primitive}", runs, resumed, progress)
    executed = 0
    gen = execute_runs(executor, todo, jobs=jobs, scheduler=scheduler)
    try:
        for rec in gen:
            rf.append(rec)
            executed += 1
            bar.step()
            if stop_after is not None and executed >= stop_after:
                break
    finally:
        close = getattr(gen, "close", None)
        if close is not None:
            close()
        rf.close()
        if progress is not None and bar.done < runs and getattr(progress, "isatty", lambda: False)():
            progress.write("\n")
    recs = tuple(sorted((r for i, r in rf.records.items() if i < runs), key=lambda r: r.run_index))
    if extra and progress is not None:
        progress.write(f"note: {len(extra)} recorded run(s) beyond --runs {runs} are ignored\n")
    return CampaignResult(records=recs, executed=executed, resumed=resumed,
                          wall_time_s=time.monotonic() - t0, run_file=rf.path)


def executor_primitive(opts: ExecutorOptions, tail_length: float, object_radius: float,
                       fix: str = "choose another --model") -> Any:
    """The planner's `Primitive` a campaign calibrates (its geometry and speeds drive the runs)."""
    from groundstation.planning.models import load_model

    model = opts.model or "paper"
    pm = load_model(model, tail_length=tail_length, object_radius=object_radius)
    if opts.primitive not in pm.primitives:
        raise BadInput(f"model {model} has no primitive {opts.primitive}; {fix}")
    return pm.primitive(opts.primitive)


def object_override(obj: Any, shape: str | None, mass: float | None, mu: float | None = None) -> Any:
    """The scenario's first object with --shape / --mass / --mu applied (same size: Table 3.1's shape study)."""
    from dataclasses import replace as dc_replace

    from groundstation.scenario import MAX_MU, SHAPES

    if shape is not None:
        if shape not in SHAPES:
            raise BadInput(f"--shape {shape!r} is unknown; use one of {', '.join(SHAPES)}")
        obj = dc_replace(obj, shape=shape)
    if mass is not None:
        if not (math.isfinite(mass) and mass > 0):
            raise BadInput(f"--mass {mass} must be a positive number of grams (the dissertation's objects: 23-30)")
        obj = dc_replace(obj, mass=mass / 1000.0)
    if mu is not None:
        if not (math.isfinite(mu) and 0 < mu <= MAX_MU):
            raise BadInput(f"--mu {mu} must be a floor friction coefficient in (0, {MAX_MU}] (the dissertation's "
                           f"cylinder: 0.6655)")
        obj = dc_replace(obj, mu=mu)
    return obj

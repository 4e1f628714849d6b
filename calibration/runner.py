"""Run engine for `tailbot calibrate primitives`: N independent runs, in parallel, resumable.

A calibration campaign executes one primitive N times from randomised initial tail
configurations (Kim 2017, §3.3.4: "we placed the robot and tail in random initial
configurations, then we executed the primitives over 20 times").  Runs are independent, so they
go to all cores (`concurrent.futures.ProcessPoolExecutor`) or to a dask.distributed scheduler.
Each finished run is appended and flushed to a JSON-lines run file beside the model file, so a
crash or Ctrl-C loses nothing and a restart only executes the missing run indices.

The executor is pluggable: any picklable callable `(run_index, seed) -> RunRecord`.  Factories are
registered by name in `EXECUTORS` (`register_executor`); the HIL integration registers its own.
"""

from __future__ import annotations

import dataclasses
import fcntl
import importlib
import json
import math
import os
import sys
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
    "model": "calibration.runner:model_factory",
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


# ------------------------------------------------------------------------------------------ executors


@dataclass(frozen=True)
class ModelExecutor:
    """Draws runs from an existing model's Gaussians: a dry run of the whole pipeline (and a check
    that a campaign of N runs recovers a known model) without a robot or a physics world."""

    primitive: str
    mean: tuple[float, ...]
    cov: tuple[tuple[float, ...], ...]
    robot_mean: tuple[float, ...] = (0.0, 0.0, 0.0)
    robot_cov: tuple[tuple[float, ...], ...] = ((0.0,) * 3,) * 3
    failure_rate: float = 0.0
    rotation: str = "cw"        # the model's sense: a run records sign * file theta (calibration/fit.py)

    def __call__(self, run_index: int, seed: int) -> RunRecord:
        rng = np.random.default_rng(seed)
        if rng.random() < self.failure_rate:
            return RunRecord(run_index, seed, None, ok=False, reason="tracking failure (simulated)")
        d = rng.multivariate_normal(self.mean, self.cov, method="eigh")
        r = rng.multivariate_normal(self.robot_mean, self.robot_cov, method="eigh")
        d[2] *= -1.0 if self.rotation == "cw" else 1.0     # continuous, counter-clockwise positive
        return RunRecord(run_index, seed, (float(d[0]), float(d[1]), float(d[2])),
                         (float(r[0]), float(r[1]), float(r[2])))


def model_factory(opts: ExecutorOptions) -> RunExecutor:
    from groundstation.planning.model_file import read_model_file

    m = read_model_file(opts.model or "paper")
    p = m.primitives.get(opts.primitive)
    if p is None or p.displacement is None:
        raise BadInput(f"model {opts.model or 'paper'} has no gaussian entry for {opts.primitive}; "
                       f"choose a primitive it has ({', '.join(m.primitives)})")
    rob = p.robot_end
    return ModelExecutor(opts.primitive, tuple(p.displacement.mean), tuple(map(tuple, p.displacement.cov)),
                         tuple(rob.mean) if rob else (0.0, 0.0, 0.0),
                         tuple(map(tuple, rob.cov)) if rob else ((0.0,) * 3,) * 3,
                         float(opts.params.get("failure_rate", 0.0)), rotation=str(p.extra.get("rotation", "cw")))




# World executor: U1/U2 compiled by the planner's own path and run on hil.world.World by the
# firmware's executor in-process (hil/inproc.py): no radio, no camera, exact tracking.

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


# ------------------------------------------------------------------------------------------ CLI


def register(sub: Any) -> None:
    """`tailbot calibrate primitives ...` (added to the calibrate command's list of sub-commands)."""
    p = sub.add_parser("primitives", help="learn a primitive's displacement model from N runs (Kim 2017 §3.3.4)",
                       description="Execute N independent runs of one motion primitive, fit the mean and "
                                   "covariance of the object displacement (cm, cm, rad) and of the robot end "
                                   "pose, and write them into a model file. Runs are resumable: finished runs "
                                   "are kept in MODEL.<primitive>.s<seed>.runs.jsonl beside --out.")
    p.add_argument("--primitive", required=True, help="primitive name: U0, U1, U2, ...")
    p.add_argument("--runs", type=int, default=20, help="number of runs (default 20, as in the dissertation)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--sim", nargs="?", const="", metavar="SCENARIO",
                     help="run in the simulated world (optional scenario name or path)")
    src.add_argument("--link", action="append", metavar="ID=URL", help="lab run: the car's MAVLink link")
    p.add_argument("--source", help="lab run: camera source for tracking")
    p.add_argument("--scenario", metavar="FILE",
                   help="lab run: scenario file (or shipped name) with the arena, floor tags, camera, the car "
                        "(its id is the --link ID) and the object to calibrate with")
    p.add_argument("--connect-timeout", type=float, default=None, metavar="S",
                   help="lab run: seconds to wait for the car's first heartbeat (default 15)")
    p.add_argument("--wait-timeout", type=float, default=None, metavar="S",
                   help="lab run: seconds to wait for the object to be put back in the working area (default 300)")
    p.add_argument("--record", metavar="DIR", help="lab run: write the session's run.tlog and events.jsonl to DIR "
                                                   "(a new or empty folder)")
    p.add_argument("--key-file", default=None,
                   help="lab run: MAVLink signing key (default ~/.config/tailbot/signing.key when it exists; "
                        "see `tailbot keys`)")
    p.add_argument("--no-sign", action="store_true", help="lab run: unsigned even when a key exists (not recommended)")
    p.add_argument("--no-camera", action="store_true",
                   help="hil executor: feed physics truth poses instead of the virtual camera + tracker")
    p.add_argument("--python", choices=("micropython", "cpython"), default=None,
                   help="hil executor: firmware interpreter (default micropython)")
    p.add_argument("--executor", help="executor: world (physics only, U1/U2), model (samples a model file), or "
                                      "one a plugin registers (hil, lab); default: hil if registered, else world "
                                      "with --sim; lab with --link")
    p.add_argument("--model", help="model executor: model file or shipped name to sample from (default paper)")
    p.add_argument("--out", required=True, metavar="MODEL.json", help="model file to write (created or updated)")
    p.add_argument("--base", default="paper",
                   help="model the new --out file starts from (its other primitives and parameters; default "
                        "paper); ignored when --out exists, which is then the base")
    p.add_argument("--merge", choices=("replace", "pool"), default="replace",
                   help="if --out already has this primitive: replace it (default) or pool the statistics")
    p.add_argument("--angles", choices=("unwrapped", "circular"), default="unwrapped",
                   help="angle statistics: unwrapped (default; continuous rotation as the executors report it) "
                        "or circular (external data known only modulo 2 pi); see calibration/README.md")
    p.add_argument("--shape", help="--sim: object shape (cylinder, square, triangle, star; default: the scenario's)")
    p.add_argument("--mass", type=float, metavar="GRAMS", help="--sim: object mass in grams (default: the scenario's)")
    p.add_argument("--mu", type=float, metavar="MU",
                   help="--sim: the object's floor friction (default: the scenario's objects[].mu, else "
                        "[hil.physics] mu_object; `tailbot calibrate identify` finds it from a lab measurement)")
    p.add_argument("--u0-d", type=float, nargs="+", metavar="CM",
                   help="U0 with the hil/lab executors: planned object travels d, cycled over the runs (default "
                        "6 10 14); the fit is the displacement per cm of d (calibration/README.md)")
    add_run_options(p)
    p.set_defaults(func=_cmd_primitives)


def add_run_options(p: Any) -> None:
    """--seed, --jobs, --scheduler, --json: how a command's runs are seeded and where they execute."""
    p.add_argument("--seed", type=int, default=1, help="base seed; run k uses SeedSequence([seed, k])")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on a dask.distributed scheduler")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")


def _choose_executor(args: Any) -> tuple[str, RunExecutor]:
    load_executor_plugins()
    name = args.executor
    if name is None:
        if args.link:
            name = "lab"
        elif "hil" in EXECUTORS:
            name = "hil"
        else:
            name = "world"
    if name == "lab" and "lab" not in EXECUTORS:
        raise BadInput("lab calibration runs need the fleet integration's 'lab' executor, which this build "
                       "does not register; use --sim or --executor model")
    if name == "lab" and not (args.link and args.source):
        raise BadInput("lab runs need both --link ID=URL and --source CAMERA")
    lab_scenario = getattr(args, "scenario", None)
    if lab_scenario is not None and args.sim is not None:
        raise BadInput("--scenario is the lab's arena file and --sim SCENARIO the simulated one; give only one")
    if name == "lab" and lab_scenario is None:
        raise BadInput("lab runs need --scenario FILE: the arena, floor tags, camera, car and object of the lab")
    factory = EXECUTORS.get(name)
    if factory is None:
        raise BadInput(f"unknown --executor {name!r}; registered: {', '.join(sorted(EXECUTORS))}")
    params: dict[str, Any] = {}
    if getattr(args, "shape", None) is not None:
        params["shape"] = args.shape
    if getattr(args, "mass", None) is not None:
        params["mass"] = args.mass
    if getattr(args, "mu", None) is not None:
        params["mu"] = args.mu
    if params and args.sim is None:
        raise BadInput("--shape, --mass and --mu choose the simulated object; add --sim (lab runs use the real "
                       "object)")
    hil_only = [f for f, v in (("--no-camera", getattr(args, "no_camera", False)),
                               ("--python", getattr(args, "python", None))) if v]
    if hil_only and name != "hil":
        raise BadInput(f"{' and '.join(hil_only)}: only for the hil executor (this campaign uses {name}); drop "
                       f"them or use --executor hil")
    lab_only = [f for f, v in (("--record", getattr(args, "record", None)),
                               ("--connect-timeout", getattr(args, "connect_timeout", None)),
                               ("--wait-timeout", getattr(args, "wait_timeout", None)),
                               ("--key-file", getattr(args, "key_file", None)),
                               ("--no-sign", getattr(args, "no_sign", False) or None)) if v is not None]
    if lab_only and name != "lab":
        raise BadInput(f"{' and '.join(lab_only)}: only for lab runs with --link (this campaign uses {name}); "
                       f"drop them")
    u0_d = getattr(args, "u0_d", None)
    if u0_d is not None:
        if args.primitive != "U0" or name not in ("hil", "lab"):
            raise BadInput(f"--u0-d sets U0's planned travels for the hil and lab executors (this campaign: "
                           f"{args.primitive} with {name}); drop it")
        if len(u0_d) < 2 or not all(math.isfinite(v) and v > 0 for v in u0_d) or len(set(u0_d)) < 2:
            raise BadInput(f"--u0-d {' '.join(map(str, u0_d))}: give at least two different positive travels in "
                           f"cm, e.g. --u0-d 6 10 14")
        params["u0_d_cm"] = tuple(u0_d)
    if getattr(args, "no_camera", False):
        params["camera"] = False
    if getattr(args, "python", None):
        params["python"] = args.python
    if getattr(args, "record", None):
        params["record"] = args.record
    if name == "lab":
        params["signing"] = {"key_file": getattr(args, "key_file", None), "no_sign": bool(getattr(args, "no_sign", False))}
    for key in ("connect_timeout", "wait_timeout"):
        v = getattr(args, key, None)
        if v is not None:
            if not (math.isfinite(v) and v > 0):
                raise BadInput(f"--{key.replace('_', '-')} must be a positive number of seconds, got {v}")
            params["object_timeout" if key == "wait_timeout" else key] = v
    opts = ExecutorOptions(primitive=args.primitive, scenario=args.sim or lab_scenario or None,
                           links=tuple(args.link or ()),
                           source=args.source, model=args.model, params=params)
    return name, factory(opts)


def _model_rotation(model: str, primitive: str) -> str:
    """The rotation sense the model file states for the primitive (default cw, the dissertation's)."""
    from groundstation.planning.model_file import read_model_file

    p = read_model_file(model).primitives.get(primitive)
    return str(p.extra.get("rotation", "cw")) if p is not None else "cw"


def _cmd_primitives(args: Any) -> int:
    from calibration.fit import fit_primitive
    from calibration.model_merge import merge_models, save_model, today
    from groundstation.planning.model_file import ModelFile, read_model_file

    if args.jobs is not None and args.jobs < 1:
        raise BadInput(f"--jobs is {args.jobs}; it must be at least 1")
    out = Path(args.out)
    name, executor = _choose_executor(args)
    rf = run_file_for(out, args.primitive, args.seed)
    try:
        res = run_campaign(executor, args.runs, rf, primitive=args.primitive, base_seed=args.seed,
                           executor_name=name, jobs=args.jobs, scheduler=args.scheduler, progress=sys.stderr,
                           object_override={k: v for k, v in (("shape", getattr(args, "shape", None)),
                                                              ("mass_g", getattr(args, "mass", None)),
                                                              ("mu", getattr(args, "mu", None)))
                                            if v is not None})
    finally:
        close = getattr(executor, "close", None)      # the lab executor's live link and camera
        if callable(close):
            close()
    rotation = getattr(executor, "rotation", None) or _model_rotation(args.model or args.base or "paper", args.primitive)
    what = "".join(f", {k} {v}" for k, v in (("scenario", args.sim or None), ("shape", getattr(args, "shape", None)),
                                               ("mass g", getattr(args, "mass", None)),
                                               ("mu", getattr(args, "mu", None))) if v is not None)
    fit = fit_primitive(args.primitive, res.records, angles=args.angles, rotation=rotation,
                        source=f"tailbot calibrate primitives ({name}, {args.runs} runs, seed {args.seed}{what})")
    run_id = {"run_file": rf.name, "base_seed": args.seed}
    model_entry = dataclasses.replace(fit.model, extra={**fit.model.extra, **run_id})
    new = ModelFile(primitives={args.primitive: model_entry}, source=model_entry.source or "", created=today())
    if out.exists() or args.base:
        old = read_model_file(out if out.exists() else args.base)
        prev = old.primitives.get(args.primitive)
        if args.merge == "pool" and prev is not None and all(prev.extra.get(k) == v for k, v in run_id.items()):
            raise BadInput(f"{out}: {args.primitive} already holds the runs of {rf.name} (seed {args.seed}); "
                           f"pooling them again would count them twice: use another --seed or --merge replace")
        new = merge_models(old, new, mode=args.merge)
    save_model(new, out)
    g = fit.model.displacement
    result = {"primitive": args.primitive, "runs": args.runs, "executed": res.executed, "resumed": res.resumed,
              "used": fit.used, "rejected": fit.rejected, "rejected_reasons": fit.rejected_reasons,
              "mean": g.mean.tolist() if g is not None else None, "cov": g.cov.tolist() if g is not None else None,
              "L_min": fit.model.l_min, "L_min_var": fit.model.l_min_var, "out": str(out), "run_file": str(rf),
              "wall_time_s": round(res.wall_time_s, 3)}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{args.primitive}: {fit.used} runs used, {fit.rejected} rejected {fit.rejected_reasons or ''}")
        if g is not None:
            print("  mean " + np.array2string(g.mean, precision=4))
            print("  cov  " + np.array2string(g.cov, precision=4).replace("\n", "\n       "))
        if fit.model.l_min is not None:
            print(f"  L_min {fit.model.l_min:.3f} cm (var {fit.model.l_min_var:.4f} cm^2)")
        print(f"  written to {out} (runs in {rf})")
    return 0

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
import json
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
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
    scenario: str | None = None          # --sim SCENARIO
    links: tuple[str, ...] = ()          # --link ID=URL (lab runs)
    source: str | None = None            # --source camera (lab runs)
    model: str | None = None             # model executor: file or shipped name to sample from
    params: dict[str, Any] = field(default_factory=dict)


ExecutorFactory = Callable[[ExecutorOptions], RunExecutor]
EXECUTORS: dict[str, ExecutorFactory] = {}


def register_executor(name: str, factory: ExecutorFactory) -> None:
    """Make an executor selectable with `--executor NAME` (the HIL and lab integrations call this)."""
    EXECUTORS[name] = factory


def run_seed(base_seed: int, run_index: int) -> int:
    """Independent, reproducible seed per run: SeedSequence([base, index]) (no overlap between runs)."""
    return int(np.random.SeedSequence([base_seed, run_index]).generate_state(1, dtype=np.uint32)[0])


def run_file_for(out: str | Path, primitive: str, base_seed: int) -> Path:
    """MODEL.json -> MODEL.U1.s<seed>.runs.jsonl beside it (one campaign per primitive and base seed)."""
    out = Path(out)
    return out.with_name(f"{out.stem}.{primitive}.s{base_seed}.runs.jsonl")


# ------------------------------------------------------------------------------------------ run file


class RunFile:
    """Append-only JSON lines: a header line, then one RunRecord per finished run (flushed, fsynced)."""

    def __init__(self, path: Path, header: dict[str, Any]) -> None:
        self.path = path
        self.header = header
        self.records: dict[int, RunRecord] = {}
        if path.exists() and path.stat().st_size > 0:
            self._read()
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            with path.open("w", encoding="utf-8") as f:
                f.write(json.dumps({"header": header}) + "\n")
        self._f: TextIO | None = None

    def _read(self) -> None:
        lines = self.path.read_text(encoding="utf-8").splitlines()
        try:
            got = json.loads(lines[0]).get("header")
        except (json.JSONDecodeError, AttributeError):
            got = None
        if not isinstance(got, dict):
            raise BadInput(f"{self.path}: not a tailbot run file (no header line); move it away or choose "
                           f"another --out")
        for key in ("primitive", "base_seed", "executor"):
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
            self.records[rec.run_index] = rec
        if valid < len(lines):
            self.path.write_text("\n".join(lines[:valid]) + "\n", encoding="utf-8")

    def append(self, rec: RunRecord) -> None:
        if self._f is None:
            self._f = self.path.open("a", encoding="utf-8")
        self._f.write(json.dumps(rec.to_json()) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())
        self.records[rec.run_index] = rec

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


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
        bar = "#" * int(round(frac * self.width))
        ran = self.done - self.start_done
        rate = f", {(time.monotonic() - self.t0) / ran:.2f} s/run" if ran else ""
        self.stream.write(f"\r{self.label} [{bar:<{self.width}}] {self.done}/{self.total} runs{rate}")
        if self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


# ------------------------------------------------------------------------------------------ backends


def _safe_call(executor: RunExecutor, index: int, seed: int) -> RunRecord:
    """An executor crash becomes a rejected run (recorded with its reason), not a lost campaign."""
    try:
        rec = executor(index, seed)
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
                 stop_after: int | None = None) -> CampaignResult:
    """Execute the missing runs of 0..runs-1 and return all of them.

    jobs: 1 = in this process, None = all cores, J = J worker processes; scheduler: a dask
    address (tcp://HOST:PORT), which takes precedence.  stop_after: stop once that many new runs
    are recorded (what a Ctrl-C does, for tests and for splitting a lab session).
    """
    if runs < 1:
        raise BadInput(f"--runs is {runs}; it must be at least 1 (the dissertation used 20)")
    header = {"primitive": primitive, "base_seed": base_seed, "executor": executor_name}
    rf = RunFile(Path(run_file), header)
    extra = sorted(i for i in rf.records if i >= runs)
    todo = [(i, run_seed(base_seed, i)) for i in range(runs) if i not in rf.records]
    resumed = runs - len(todo)
    t0 = time.monotonic()
    bar = Progress(f"calibrate {primitive}", runs, resumed, progress)
    executed = 0
    gen: Iterable[RunRecord]
    if not todo:
        gen = iter(())
    elif scheduler:
        gen = _dask(executor, todo, scheduler)
    elif jobs == 1 or len(todo) == 1:
        gen = _serial(executor, todo)
    else:
        gen = _processes(executor, todo, jobs or os.cpu_count() or 1)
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
        if progress is not None and bar.done < runs:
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

    def __call__(self, run_index: int, seed: int) -> RunRecord:
        rng = np.random.default_rng(seed)
        if rng.random() < self.failure_rate:
            return RunRecord(run_index, seed, None, ok=False, reason="tracking failure (simulated)")
        d = rng.multivariate_normal(self.mean, self.cov, method="eigh")
        r = rng.multivariate_normal(self.robot_mean, self.robot_cov, method="eigh")
        d[2] %= 2 * np.pi
        return RunRecord(run_index, seed, (float(d[0]), float(d[1]), float(d[2])),
                         (float(r[0]), float(r[1]), float(r[2])))


def _model_factory(opts: ExecutorOptions) -> RunExecutor:
    from calibration.models import load_model

    m = load_model(opts.model or "paper")
    p = m.primitives.get(opts.primitive)
    if p is None or p.displacement is None:
        raise BadInput(f"model {opts.model or 'paper'} has no gaussian entry for {opts.primitive}; "
                       f"choose a primitive it has ({', '.join(m.primitives)})")
    rob = p.robot_end
    return ModelExecutor(opts.primitive, tuple(p.displacement.mean), tuple(map(tuple, p.displacement.cov)),
                         tuple(rob.mean) if rob else (0.0, 0.0, 0.0),
                         tuple(map(tuple, rob.cov)) if rob else ((0.0,) * 3,) * 3,
                         float(opts.params.get("failure_rate", 0.0)))


register_executor("model", _model_factory)


def _world_factory(opts: ExecutorOptions) -> RunExecutor:
    try:
        import hil.world  # noqa: F401
    except ImportError as exc:
        raise BadInput("the physics world (hil.world) is not available in this build; calibrate with "
                       "--executor model, or install the HIL harness") from exc
    raise BadInput(f"the world executor does not implement {opts.primitive} yet; use --executor model")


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
    p.add_argument("--executor", help=f"executor name (registered: {', '.join(sorted(EXECUTORS)) or 'none'}; "
                                      f"default: hil or world with --sim, lab with --link)")
    p.add_argument("--model", help="model executor: model file or shipped name to sample from (default paper)")
    p.add_argument("--out", required=True, metavar="MODEL.json", help="model file to write (created or updated)")
    p.add_argument("--base", default="paper",
                   help="model the new --out file starts from (its other primitives and parameters; default "
                        "paper); ignored when --out exists, which is then the base")
    p.add_argument("--merge", choices=("replace", "pool"), default="replace",
                   help="if --out already has this primitive: replace it (default) or pool the statistics")
    p.add_argument("--angles", choices=("circular", "unwrapped"), default="circular",
                   help="rotation convention for the fit (see calibration/README.md)")
    p.add_argument("--seed", type=int, default=1, help="base seed; run k uses SeedSequence([seed, k])")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on a dask.distributed scheduler")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.set_defaults(func=_cmd_primitives)


def _choose_executor(args: Any) -> tuple[str, RunExecutor]:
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
    factory = EXECUTORS.get(name) or (_world_factory if name == "world" else None)
    if factory is None:
        raise BadInput(f"unknown --executor {name!r}; registered: {', '.join(sorted(EXECUTORS))}")
    opts = ExecutorOptions(primitive=args.primitive, scenario=args.sim or None, links=tuple(args.link or ()),
                           source=args.source, model=args.model)
    return name, factory(opts)


def _cmd_primitives(args: Any) -> int:
    from calibration.fit import fit_primitive
    from calibration.models import ModelFile, load_model, merge_models, save_model, today

    if args.jobs is not None and args.jobs < 1:
        raise BadInput(f"--jobs is {args.jobs}; it must be at least 1")
    out = Path(args.out)
    name, executor = _choose_executor(args)
    rf = run_file_for(out, args.primitive, args.seed)
    res = run_campaign(executor, args.runs, rf, primitive=args.primitive, base_seed=args.seed,
                       executor_name=name, jobs=args.jobs, scheduler=args.scheduler, progress=sys.stderr)
    fit = fit_primitive(args.primitive, res.records, angles=args.angles,
                        source=f"tailbot calibrate primitives ({name}, {args.runs} runs, seed {args.seed})")
    run_id = {"run_file": rf.name, "base_seed": args.seed}
    model_entry = dataclasses.replace(fit.model, extra={**fit.model.extra, **run_id})
    new = ModelFile(primitives={args.primitive: model_entry}, source=model_entry.source or "", created=today())
    if out.exists() or args.base:
        old = load_model(out if out.exists() else args.base)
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

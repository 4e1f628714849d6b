"""One study trial, reduced to what the tables need: by the study's kind, one seeded `tailbot sim`
run ("sim"), one calibration run of a primitive by a calibration executor ("primitive": the full HIL
loop or the world executor, Table 3.1), or one multi-object planning run ("plan_multi", no HIL).

Why a picklable callable `(index, seed) -> RunRecord`: it is the calibration campaigns' executor
shape, so trials go through the same run engine (serial, processes, or a dask cluster).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calibration.fit import RunRecord
from hil.study.spec import Cell, Study


def trial_seed(study: Study, trial: int) -> int:
    """The same seeds in every cell (common random numbers: cells differ only by their settings).

    A primitive trial takes the calibration campaign's seed of run k (`SeedSequence([seed, k])`), so a
    cell repeats `tailbot calibrate primitives --seed SEED` run for run."""
    if study.kind == "primitive":
        from calibration.runner import run_seed

        return run_seed(study.seed, trial)
    return study.seed + trial


def _inside(poly: list[tuple[float, float]], x: float, y: float) -> bool:
    inside = False
    n = len(poly)
    for i in range(n):
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < (x2 - x1) * (y - y1) / (y2 - y1) + x1:
            inside = not inside
    return inside


def _seg_dist(px: float, py: float, a: tuple[float, float], b: tuple[float, float]) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    t = max(0.0, min(1.0, ((px - a[0]) * dx + (py - a[1]) * dy) / (dx * dx + dy * dy or 1e-12)))
    return math.hypot(px - a[0] - t * dx, py - a[1] - t * dy)


def collided(track: list[list[float]], obstacles: list[list[tuple[float, float]]], radius: float) -> bool:
    """The object's recorded path came within its radius of (or into) a static obstacle."""
    for x, y, *_ in track:
        for poly in obstacles:
            if _inside(poly, x, y) or min(_seg_dist(x, y, poly[i], poly[(i + 1) % len(poly)])
                                          for i in range(len(poly))) < radius:
                return True
    return False


@dataclass(frozen=True)
class TrialExecutor:
    """`(index, seed) -> RunRecord` for a study; index = cell * trials + trial."""

    study: Study
    out: str
    camera: bool = False
    python: str = "micropython"

    def cell_of(self, index: int) -> tuple[Cell, int]:
        c, k = divmod(index, self.study.trials)
        return self.study.cells[c], k

    def __call__(self, index: int, seed: int) -> RunRecord:
        cell, k = self.cell_of(index)
        if self.study.kind == "primitive":
            return primitive_trial(cell, index, k, seed, camera=self.camera, python=self.python)
        if self.study.kind == "plan_multi":
            return plan_trial(cell, index, k, seed)
        if self.study.kind == "sim_multi":
            return self.multi_trial(cell, index, k, seed)
        return self.sim_trial(cell, index, k, seed)

    def multi_trial(self, cell: Cell, index: int, k: int, seed: int) -> RunRecord:
        """One multi-object HIL run: a shipped/user scenario, or the §4.5.1 lab instance of `seed`."""
        from hil.simrun import SimOptions, run_scenario

        sc = multi_instance(cell, seed)
        folder = fresh_folder(Path(self.out) / "trials" / f"c{index // self.study.trials:02d}-t{k:03d}")
        res = _not_interrupted(run_scenario(sc, SimOptions(seed=seed, out=str(folder), camera=self.camera,
                                                           python=self.python, max_time=cell.max_time,
                                                           model=cell.model, progress=False)))
        return RunRecord(index, seed, None, ok=True, reason=res.get("reason", ""),
                         duration_s=res.get("sim_time_s"), extra=reduce_multi(sc, cell, k, res))

    def sim_trial(self, cell: Cell, index: int, k: int, seed: int) -> RunRecord:
        from groundstation.scenario import load_scenario
        from groundstation.task_setup import with_planner
        from hil.simrun import SimOptions, run_scenario

        sc = with_planner(load_scenario(cell.scenario), variant=cell.variant, primitives=cell.primitives,
                          preferences=cell.preferences)
        folder = fresh_folder(Path(self.out) / "trials" / f"c{index // self.study.trials:02d}-t{k:03d}")
        res = _not_interrupted(run_scenario(sc, SimOptions(seed=seed, out=str(folder), camera=self.camera,
                                                           python=self.python, max_time=cell.max_time,
                                                           model=cell.model, progress=False)))
        return RunRecord(index, seed, None, ok=True, reason=res.get("reason", ""),
                         duration_s=res.get("sim_time_s"), extra=reduce(sc, cell, k, res, self.study))


def _not_interrupted(res: dict[str, Any]) -> dict[str, Any]:
    """The run's result, unless Ctrl-C ended it: then the study stops (KeyboardInterrupt) and the trial is
    not recorded, so a resume runs it again.

    Why: the run loop turns Ctrl-C into an operator stop of the cars and returns normally; recorded, that
    trial read "interrupted by the operator" as a result and the study went on with the next one (fig3_15,
    session 12: one Ctrl-C cost a trial and stopped nothing)."""
    if res.get("stopped_by") == "operator":
        raise KeyboardInterrupt
    return res


def fresh_folder(folder: Path) -> Path:
    """The trial's run folder, emptied of what a killed attempt left (the engine only runs trials that have
    no record yet, so anything there is a torn run; `tailbot sim --out` refuses a non-empty folder and the
    resumed trial was recorded as an executor error)."""
    import shutil

    if folder.is_dir() and any(folder.iterdir()):
        shutil.rmtree(folder)
    return folder


def reduce(sc: Any, cell: Cell, trial: int, res: dict[str, Any], study: Study) -> dict[str, Any]:
    """The trial's figures: final pose and error, time, primitive mix, collision, arrival, prediction."""
    oid = sc.task.object
    folder = Path(res["out_dir"])
    track: list[list[float]] = []
    try:
        for line in (folder / "events.jsonl").read_text().splitlines():
            e = json.loads(line)
            if e.get("kind") == "poses" and oid in (e.get("entities") or {}):
                track.append(e["entities"][oid])
    except OSError:
        pass
    obstacles = [list(ob.polygon) for ob in sc.arena.obstacles]
    obj = sc.object(oid)
    err = res["goal_errors"].get(oid)
    costs = (res.get("planned") or {}).get("costs") or {}
    return {"cell": cell.label, "trial": trial, "success": bool(res["success"]),
            "final": res["objects"].get(oid), "error": err,
            "arrived": err is not None and err <= study.arrival_radius,
            "time_s": res.get("sim_time_s"), "primitives": res.get("primitives", []),
            "collision": collided(track, obstacles, obj.size) if obstacles else False,
            "predicted_time_s": costs.get("time"), "predicted_goal_probability": costs.get("goal_probability"),
            "planned_primitives": (res.get("planned") or {}).get("primitives"),
            "wall_time_s": res.get("wall_time_s"), "out_dir": str(folder)}


def multi_instance(cell: Cell, seed: int) -> Any:
    """A sim_multi cell's scenario: the file, or `lab_instance(seed, **random)`."""
    if "random" in cell.params:
        from groundstation.mocct.instances import lab_instance

        return lab_instance(seed, **cell.params["random"])
    from groundstation.scenario import load_scenario

    return load_scenario(cell.scenario)


def reduce_multi(sc: Any, cell: Cell, trial: int, res: dict[str, Any]) -> dict[str, Any]:
    """A multi-object trial's figures: formula held, objects per goal, time, failures, why it ended."""
    final = res.get("objects") or {}
    at: dict[str, int] = {g.id: 0 for g in sc.goals}
    for o in sc.objects:
        p = final.get(o.id)
        for g in sc.goals:
            if p is not None and math.hypot(p[0] - g.position[0], p[1] - g.position[1]) <= g.radius:
                at[g.id] += 1
                break
    moved = sum(1 for o in sc.objects if o.id in final
                and math.hypot(final[o.id][0] - o.pose[0], final[o.id][1] - o.pose[1]) > 0.15)
    planned = res.get("planned") or {}
    return {"cell": cell.label, "trial": trial, "instance": sc.name, "formula": sc.task.formula,
            "n": len(sc.objects), "m": len(sc.robots), "success": bool(res["success"]),
            "satisfied": res.get("satisfied"), "at_goals": at, "moved": moved,
            "time_s": res.get("sim_time_s"), "failures": res.get("failures"), "replans": res.get("replans"),
            "primitives_executed": res.get("primitives_executed"), "stopped_by": res.get("stopped_by"),
            "planned_cost": planned.get("cost"), "planned_steps": planned.get("steps"),
            "plan_algo": planned.get("algo"), "planning_time_s": planned.get("planning_time_s"),
            "wall_time_s": res.get("wall_time_s"), "out_dir": res.get("out_dir")}


def primitive_trial(cell: Cell, index: int, k: int, seed: int, *, camera: bool, python: str) -> RunRecord:
    """Run k of the cell's calibration campaign, by the executor the campaign itself would build.

    The record keeps the measured displacement (x cm, y cm, continuous rotation ccw rad), θ in the
    model-file convention (sense · rotation, as Table 3.1 lists it), the straight-line distance and,
    for the loop, what physics says beside what the tracker measured."""
    from calibration.runner import EXECUTORS, ExecutorOptions
    from groundstation.planning.models import load_model

    p = cell.params
    name = p.get("executor", "hil")
    params: dict[str, Any] = {k2: p[k2] for k2 in ("shape", "mass", "mu") if k2 in p}
    if name == "hil":
        params.update(camera=bool(p.get("camera", camera)), python=python)
    model = cell.model or "paper"
    execu = EXECUTORS[name](ExecutorOptions(primitive=p["primitive"], scenario=cell.scenario, model=model,
                                            params=params))
    rec = execu(k, seed)
    out: dict[str, Any] = {"cell": cell.label, "trial": k, "primitive": p["primitive"], "executor": name,
                           "shape": p.get("shape"), "success": rec.ok, "displacement": None,
                           "sim_time_s": rec.extra.get("sim_time_s"), "wall_time_s": rec.extra.get("wall_time_s")}
    if rec.ok and rec.displacement is not None:
        x, y, th = rec.displacement
        sense = load_model(model).primitive(p["primitive"]).measured_sense
        out.update(displacement=[round(v, 3) for v in rec.displacement], theta_file=round(sense * th, 4),
                   distance=round(math.hypot(x, y), 3),
                   robot_end=None if rec.robot_end is None else [round(v, 4) for v in rec.robot_end])
        td = rec.extra.get("truth_displacement")
        if td is not None:
            out.update(truth_displacement=td, truth_distance=round(math.hypot(td[0], td[1]), 3))
    return RunRecord(index, seed, None, ok=rec.ok, reason=rec.reason, duration_s=rec.duration_s, extra=out)


def plan_instance(cell: Cell, seed: int) -> Any:
    """The cell's multi-object scenario: a shipped/user file, or §4.5.1's random family at `seed`."""
    if "random" in cell.params:
        from groundstation.mocct.instances import random_scenario

        r = cell.params["random"]
        return random_scenario(r["n"], r.get("m", 2), seed=seed, size=r.get("size", 3.0), c1=r.get("c1", 1),
                               c2=r.get("c2", 3), tail=r.get("tail", 1.0))
    from groundstation.scenario import load_scenario

    return load_scenario(cell.scenario)


def plan_trial(cell: Cell, index: int, k: int, seed: int) -> RunRecord:
    """One planning run: time (wall s, this machine), cost (m), states expanded, the certified bound.

    A run over its time limit is a finished trial with `finished: false` (the dissertation's
    "> budget"), not a failure: the study records how far it got."""
    import time

    from groundstation.mocct import SearchLimit, plan_multi

    sc = plan_instance(cell, seed)
    algo = cell.params["algorithm"]
    mode = cell.params.get("mode")
    limit = cell.params.get("time_limit", 20.0)
    out: dict[str, Any] = {"cell": cell.label, "trial": k, "algorithm": algo, "instance": sc.name,
                           "mode": mode or sc.task.mode, "n": len(sc.objects), "m": len(sc.robots),
                           "time_limit_s": limit}
    t0 = time.perf_counter()
    try:
        plan = plan_multi(sc, algo, mode=mode, time_limit=limit)
    except SearchLimit as exc:
        out.update(finished=False, time_s=round(time.perf_counter() - t0, 4), expanded=exc.expanded,
                   cost=None, lower_bound=exc.bound, steps=None, success=False)
        return RunRecord(index, seed, None, ok=True, reason=str(exc), extra=out)
    out.update(finished=True, time_s=round(time.perf_counter() - t0, 4), expanded=plan.expanded_states,
               cost=round(plan.cost, 6), lower_bound=None if plan.lower_bound is None else round(plan.lower_bound, 6),
               steps=len(plan.steps), final_sites=plan.final_sites, success=True)
    return RunRecord(index, seed, None, ok=True, extra=out)

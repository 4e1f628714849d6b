"""One study trial: one seeded `tailbot sim` run of a cell, reduced to what the tables need.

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
    """The same seeds in every cell (common random numbers: cells differ only by their settings)."""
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
        from groundstation.scenario import load_scenario
        from groundstation.task_setup import with_planner
        from hil.simrun import SimOptions, run_scenario

        cell, k = self.cell_of(index)
        sc = with_planner(load_scenario(cell.scenario), variant=cell.variant, primitives=cell.primitives,
                          preferences=cell.preferences)
        folder = Path(self.out) / "trials" / f"c{index // self.study.trials:02d}-t{k:03d}"
        res = run_scenario(sc, SimOptions(seed=seed, out=str(folder), camera=self.camera, python=self.python,
                                          max_time=cell.max_time, model=cell.model, progress=False))
        return RunRecord(index, seed, None, ok=True, reason=res.get("reason", ""),
                         duration_s=res.get("sim_time_s"), extra=reduce(sc, cell, k, res, self.study))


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

"""The run's result document, the same keys for `tailbot sim` and `tailbot run` (CONTRACTS.md).

Why: a lab run must report what a HIL run reports (primitives, replans, why it stopped), so an
operator can compare the two; entry points add only what is theirs (sim time, radio statistics).
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from groundstation.geometry import Pose
from groundstation.runtime.loop import RunEnd
from groundstation.scenario import Scenario
from groundstation.task_setup import goal_errors, plan_summary, task_success


def run_result(sc: Scenario, executive: Any, plan: Any, final: Mapping[str, Pose], *, seed: int, folder: Path,
               end: RunEnd, **extra: Any) -> dict[str, Any]:
    """`final`: the objects' final poses (physics truth in the HIL, last tracked poses in the lab)."""
    out = executive.out
    doc: dict[str, Any] = {
        "success": bool(out.success),
        "reason": out.reason,
        "scenario": sc.name,
        "seed": seed,
        "objects": {o.id: [round(v, 4) for v in final[o.id]] for o in sc.objects if o.id in final},
        "goal_errors": goal_errors(sc, final),
        "primitives_executed": out.primitives_executed,
        "primitives": list(out.primitives),
        "replans": out.replans,
        "failures": out.failures,
        "recoveries": getattr(executive, "recoveries", 0),
        "planned": plan_summary(sc, plan),
        "stopped_by": None if end.kind == "done" else end.kind,
        "stop_acknowledged": end.acked,     # a guard's stop, or the disarm after the executive's own failure
        "out_dir": str(folder),
        "firmware_heap": firmware_heap(executive),
        **extra,
    }
    doc["success"], more = task_success(sc, out, final)
    doc.update(more)
    return doc


def firmware_heap(executive: Any) -> dict[str, dict[str, int]]:
    """Each car's last heap report (live, peak since boot, free; bytes), for the cars that sent one."""
    links = getattr(getattr(executive, "fleet", None), "links", None) or {}
    out = {}
    for car, link in links.items():
        heap = getattr(getattr(link, "session", None), "heap", None)
        if isinstance(heap, dict):
            out[car] = dict(heap)
    return out


def write_run_report(folder: Path, sc: Scenario, who: str = "tailbot") -> None:
    """report.png from the run's `poses` records; a report problem never loses the run's records."""
    try:
        from groundstation.fleet.records import read_events
        from groundstation.report import tracks_from_events, write_report

        tracks = tracks_from_events(read_events(folder / "events.jsonl"))
        write_report(folder, sc, tracks, planned=None)
    except Exception as exc:  # noqa: BLE001 - a report problem must not lose the run's records
        print(f"{who}: report PNG not written ({exc})", file=sys.stderr)

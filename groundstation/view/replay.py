"""A run folder read back for the page: pose frames, events, the scene and how the run ended.

Why from events.jsonl alone: every record is flushed as written, so a run killed mid-way (no
summary.json) replays up to its last complete line, with no car or simulator running.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from groundstation.errors import BadInput
from groundstation.fleet.records import EVENTS_NAME, SUMMARY_NAME, read_events
from groundstation.view.scene import scene_from_poses

PER_CYCLE = frozenset({"poses", "script_status", "scene"})


def check_run_dir(run_dir: str | Path) -> Path:
    p = Path(run_dir)
    if not p.is_dir():
        raise BadInput(f"{p}: no such run folder; give a folder written by `tailbot sim` or `tailbot run` (runs/...)")
    if not (p / EVENTS_NAME).is_file():
        raise BadInput(f"{p} has no {EVENTS_NAME}, so it is not a run folder; give one written by `tailbot sim` "
                       "or `tailbot run`")
    return p


def load_run(run_dir: str | Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(scene, replay document) of a run folder; BadInput when it is not one."""
    p = check_run_dir(run_dir)
    events = read_events(p / EVENTS_NAME)
    frames = [{"t": e["t"], "poses": e.get("entities", {}), "captured": e.get("captured", {})}
              for e in events if e.get("kind") == "poses"]
    scene = next(({k: v for k, v in e.items() if k not in ("t", "kind")} for e in events if e.get("kind") == "scene"),
                 None)
    name = next((str(e.get("scenario")) for e in events if e.get("kind") == "plan"), p.name)
    if scene is None:
        scene = _scene_of(name) or scene_from_poses(name, frames[0]["poses"] if frames else {})
    summary = _summary(p)
    return scene, {"folder": str(p), "frames": frames,
                   "events": [e for e in events if e.get("kind") not in PER_CYCLE],
                   "summary": summary, "ended": _ended(summary, events)}


def _scene_of(name: str) -> dict[str, Any] | None:
    """An old folder (before `scene` records): the shipped scenario of that name, when there is one."""
    from groundstation.scenario import builtin_scenarios, load_scenario
    from groundstation.view.scene import scene_json

    for ref in builtin_scenarios():
        try:
            sc = load_scenario(ref)
        except BadInput:
            continue
        if sc.name == name:
            return scene_json(sc)
    return None


def _summary(p: Path) -> dict[str, Any] | None:
    try:
        doc = json.loads((p / SUMMARY_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def _ended(summary: dict[str, Any] | None, events: list[dict[str, Any]]) -> dict[str, Any]:
    if summary is not None:
        return {"kind": summary.get("stopped_by") or ("done" if summary.get("success") else "failed"),
                "reason": summary.get("reason", "")}
    fin = next((e for e in reversed(events) if e.get("kind") == "finished"), None)
    if fin is not None:
        return {"kind": "done" if fin.get("success") else "failed", "reason": fin.get("reason", "")}
    last = events[-1]["t"] if events else 0.0
    return {"kind": "killed", "reason": f"no summary: the run was killed; its records end at t = {last:.2f} s"}

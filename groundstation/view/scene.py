"""The static picture of a run: arena, obstacles, goals, floor markers, cars and objects.

Why a record of its own (`scene` in events.jsonl): a run folder must replay without the scenario
file it was started from (a lab's own file may have moved, a shipped one may have changed).
"""

from __future__ import annotations

from typing import Any

from groundstation.scenario import Scenario


def scene_json(sc: Scenario) -> dict[str, Any]:
    """Everything the page draws that does not move, in arena units (metres, origin at the centre)."""
    return {
        "name": sc.name,
        "arena": {"size": list(sc.arena.size),
                  "obstacles": [[list(p) for p in ob.polygon] for ob in sc.arena.obstacles]},
        "goals": [{"id": g.id, "position": list(g.position), "radius": g.radius} for g in sc.goals],
        "markers": [{"id": m.id, "position": list(m.position), "size": m.size} for m in sc.markers],
        "cars": [{"id": r.id, "pose": list(r.pose), "tail": r.tail.length} for r in sc.robots],
        "objects": [{"id": o.id, "pose": list(o.pose), "size": o.size, "shape": o.shape,
                     "labels": list(o.labels)} for o in sc.objects],
    }


def scene_from_poses(name: str, entities: dict[str, list[float]]) -> dict[str, Any]:
    """A stand-in scene for an old run folder without a `scene` record: a box around the poses."""
    xs = [p[0] for p in entities.values()] or [0.0]
    ys = [p[1] for p in entities.values()] or [0.0]
    w = 2 * max(1.0, max(abs(v) for v in xs) + 0.5)
    h = 2 * max(1.0, max(abs(v) for v in ys) + 0.5)
    return {"name": name, "arena": {"size": [w, h], "obstacles": []}, "goals": [], "markers": [],
            "cars": [{"id": k, "pose": p, "tail": 0.7} for k, p in entities.items() if k.startswith("r")],
            "objects": [{"id": k, "pose": p, "size": 0.075, "shape": "cylinder", "labels": []}
                        for k, p in entities.items() if not k.startswith("r")]}

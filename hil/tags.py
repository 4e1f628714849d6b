"""Tags for scenarios that give none: the HIL places what a lab would have put on the floor and cars.

Why: the scenario schema makes `tag` tables and `[[markers]]` optional (a planning-only file needs
neither), but the virtual camera and the tracker can only see what carries a tag. Without this a
tagless scenario run with the camera sat idle for its whole budget. Free id ranges (documented in
hil/README.md): floor markers 0-19, robots 20-39, objects 40-99; the lowest unused id is taken.
Defaults: 0.10 m tags (objects smaller than that get one that fits), 0.12 m high on a car, 0.05 m
on an object; four floor markers inset 0.3 m from the arena corners.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from groundstation.scenario import Marker, Scenario, Tag

MARKER_IDS = range(0, 20)
ROBOT_IDS = range(20, 40)
OBJECT_IDS = range(40, 100)
MARKER_INSET = 0.3


def _free(used: set[int], ids: range, what: str) -> int:
    for i in ids:
        if i not in used:
            used.add(i)
            return i
    raise ValueError(f"no free tag id left for {what} in {ids.start}-{ids.stop - 1}; give tags in the scenario")


def with_default_tags(sc: Scenario) -> tuple[Scenario, dict[str, Any]]:
    """The scenario with tags and markers filled in where missing, and what was assigned (for records)."""
    used = {m.id for m in sc.markers}
    used |= {e.tag.id for e in (*sc.robots, *sc.objects) if e.tag is not None}
    assigned: dict[str, Any] = {}
    markers = sc.markers
    if not markers:
        hw, hh = sc.arena.size[0] / 2 - MARKER_INSET, sc.arena.size[1] / 2 - MARKER_INSET
        corners = ((-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh))
        markers = tuple(Marker(_free(used, MARKER_IDS, "a floor marker"), (round(x, 3), round(y, 3)))
                        for x, y in corners)
        assigned["markers"] = [{"id": m.id, "position": list(m.position), "size": m.size} for m in markers]
    robots = []
    for r in sc.robots:
        if r.tag is None:
            r = replace(r, tag=Tag(_free(used, ROBOT_IDS, f"robot {r.id}"), size=0.10, height=0.12))
            assigned.setdefault("tags", {})[r.id] = {"id": r.tag.id, "size": r.tag.size, "height": r.tag.height}
        robots.append(r)
    objects = []
    for o in sc.objects:
        if o.tag is None:
            size = 0.10 if o.size >= 0.06 else round(1.4 * o.size, 3)
            o = replace(o, tag=Tag(_free(used, OBJECT_IDS, f"object {o.id}"), size=size, height=0.05))
            assigned.setdefault("tags", {})[o.id] = {"id": o.tag.id, "size": o.tag.size, "height": o.tag.height}
        objects.append(o)
    if not assigned:
        return sc, {}
    return replace(sc, markers=markers, robots=tuple(robots), objects=tuple(objects)), assigned


def untagged(sc: Scenario) -> list[str]:
    """Cars and task objects without a tag: a lab run or `tailbot track` cannot see them."""
    return [e.id for e in (*sc.robots, *sc.objects) if e.tag is None]

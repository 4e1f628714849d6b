"""Thin adapter: one MOCCT plan action (groundstation/mocct/plan.py `Action`) -> scripts per car.

An action has `robots`, `op` (transit | transfer | dock | split), `from_site`, `to_site`,
`objects` and `path` (site positions; for a multi-site bundle the hull tour, then the goal).
Two-robot actions come back as a coordinated group for `Dispatcher.dispatch_group`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from groundstation.fleet import compile as C

Pose = tuple[float, float, float]
Point = tuple[float, float]


class ActionLike(Protocol):
    robots: tuple[str, ...]
    op: str
    from_site: str
    to_site: str
    objects: tuple[str, ...]
    path: Sequence[Point]


@dataclass(frozen=True)
class CompiledAction:
    """Scripts per car for one action; `group` is set when they must start together."""

    op: str
    scripts: dict[str, C.Compiled]
    group: str | None


def bundle_circle(points: Sequence[Point], object_radius: float, geo: C.TowGeometry) -> tuple[Point, float]:
    """Centre and wind radius that encloses a bundle of objects at `points`."""
    cx = sum(p[0] for p in points) / len(points)
    cy = sum(p[1] for p in points) / len(points)
    spread = max(math.dist((cx, cy), p) for p in points)
    return (cx, cy), max(geo.wind_radius, spread + object_radius + 0.05)


def compile_action(action: ActionLike, poses: Mapping[str, Pose], sysids: Mapping[str, int],
                   new_id: Callable[[], int], lim: C.CarLimits | None = None, geo: C.TowGeometry | None = None,
                   target_tags: Mapping[str, int] | None = None, object_radius: float = 0.075,
                   label: str = "") -> CompiledAction:
    """Scripts for every car of `action`, from the cars' current `poses`."""
    lim, geo = lim or C.CarLimits(), geo or C.TowGeometry()
    robots, op = tuple(action.robots), action.op.lower()
    missing = [r for r in robots if r not in poses]
    if missing:
        raise ValueError(f"no current pose for {', '.join(missing)}; track the car before dispatching")
    path = [tuple(p) for p in action.path]
    if not path:
        raise ValueError(f"{op} action from {action.from_site} to {action.to_site} has an empty path")
    goal = (float(path[-1][0]), float(path[-1][1]))
    group = f"{label or op}:{'+'.join(robots)}:{action.from_site}->{action.to_site}" if len(robots) == 2 else None
    tag = -1
    if target_tags and action.objects:
        tag = int(target_tags.get(action.objects[0], -1))
    if op == "transit" and len(robots) == 1:
        return CompiledAction(op, {robots[0]: C.transit(poses[robots[0]], goal, new_id(), lim)}, None)
    if op in ("transit", "transfer") and len(robots) == 2:
        lead, foll = robots
        out = C.pair_tow(poses[lead], goal, ids=(new_id(), new_id()), leader_sysid=sysids[lead], lim=lim, geo=geo)
        return CompiledAction(op, {lead: out["leader"], foll: out["follower"]}, group)
    if op == "transfer":
        sources = path[:-1] if len(path) > 1 else path
        centre, radius = bundle_circle(sources, object_radius, geo)
        g = C.TowGeometry(radius, geo.wind_turns, geo.tail_length, geo.dock_radius, geo.pair_offset,
                          geo.split_distance)
        comp = C.transfer(poses[robots[0]], centre, goal, new_id(), lim, g, target=tag)
        return CompiledAction(op, {robots[0]: comp}, None)
    if op == "dock" and len(robots) == 2:
        a, f = robots
        out = C.dock(poses[a], poses[f], ids=(new_id(), new_id()), sysids=(sysids[a], sysids[f]), lim=lim, geo=geo)
        return CompiledAction(op, {a: out["anchor"], f: out["follower"]}, group)
    if op == "split" and len(robots) == 2:
        leaving, staying = robots
        out = C.split(poses[staying], poses[leaving], ids=(new_id(), new_id()), lim=lim, geo=geo)
        return CompiledAction(op, {staying: out["hold"], leaving: out["drive"]}, group)
    raise ValueError(f"cannot compile MOCCT action {op!r} for {len(robots)} robot(s); "
                     "expected transit/transfer (1 or 2), dock (2) or split (2)")

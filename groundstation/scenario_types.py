"""The frozen dataclasses a scenario file parses into (docs/scenario.md, schema 1).

Why a module of its own: the parser (scenario.py) builds them and the semantic checker
(scenario_check.py) reads them; the parser runs the checker, so the types live apart from both
(no import circle). `groundstation.scenario` re-exports every name here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from groundstation.errors import BadInput
from groundstation.geometry import Point, Pose

SCHEMA = 1


@dataclass(frozen=True)
class Tag:
    id: int
    size: float = 0.10
    height: float = 0.0
    offset: Point = (0.0, 0.0)
    yaw: float = 0.0


@dataclass(frozen=True)
class Marker:
    id: int
    position: Point
    size: float = 0.10
    yaw: float = 0.0


@dataclass(frozen=True)
class Obstacle:
    polygon: tuple[Point, ...]


@dataclass(frozen=True)
class Arena:
    size: Point
    obstacles: tuple[Obstacle, ...] = ()

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """True when (x, y) lies inside the arena shrunk by `margin` (arena centred on the origin)."""
        hw, hh = self.size[0] / 2 - margin, self.size[1] / 2 - margin
        return -hw <= x <= hw and -hh <= y <= hh


@dataclass(frozen=True)
class Camera:
    calibration: Path | None = None
    height: float = 3.0
    resolution: tuple[int, int] = (1920, 1080)
    position: Point = (0.0, 0.0)


@dataclass(frozen=True)
class Tail:
    length: float = 0.70
    mass: float = 0.035
    links: int = 18


@dataclass(frozen=True)
class Robot:
    id: str
    pose: Pose
    tail: Tail = Tail()
    tag: Tag | None = None
    mass: float = 0.7


@dataclass(frozen=True)
class Object:
    id: str
    pose: Pose
    shape: str = "cylinder"
    size: float = 0.075
    mass: float = 0.030
    labels: tuple[str, ...] = ()
    tag: Tag | None = None
    mu: float | None = None              # floor friction μ_o; None: the HIL's [hil.physics] mu_object


@dataclass(frozen=True)
class Goal:
    id: str
    position: Point
    heading: float | None = None
    radius: float = 0.30


@dataclass(frozen=True)
class Task:
    kind: str = "single"
    object: str | None = None
    goal: str | None = None
    formula: str | None = None
    capacity_single: int = 1
    capacity_pair: int = 5
    combine: str = "max"
    mode: str = "both"
    capacity_kind: str = "count"


@dataclass(frozen=True)
class Preferences:
    """The preference vector α of eq 3.2; α_time + α_accuracy + α_safety = 1 (§3.5.2.3)."""

    time: float = 0.0002
    accuracy: float = 0.9998
    safety: float = 0.0


GOAL_TERMS = ("closeness", "inside")


@dataclass(frozen=True)
class PlannerSpec:
    """The scenario's [planner] table (docs/scenario.md); the planner itself is `planning.planner.Planner`."""

    variant: str = "adjustable+replanning"
    primitives: tuple[str, ...] = ("U0", "U1", "U2")
    preferences: Preferences = Preferences()
    nodes: int = 20000
    particles: int = 50
    model: str = "paper"
    replan_threshold: float = 0.10
    wall_slide: bool = False         # a strike thrown into an arena wall slides along it (planning/walls.py)
    goal_term: str = "closeness"     # J2's goal part: "closeness" (nearer the centre is better) | "inside"


@dataclass(frozen=True)
class Scenario:
    name: str
    arena: Arena
    robots: tuple[Robot, ...]
    objects: tuple[Object, ...]
    goals: tuple[Goal, ...]
    task: Task
    planner: PlannerSpec = PlannerSpec()
    camera: Camera = Camera()
    markers: tuple[Marker, ...] = ()
    seed: int = 1
    hil: dict[str, Any] = field(default_factory=dict)
    source: Path | None = None
    schema: int = SCHEMA

    def robot(self, rid: str) -> Robot:
        return _by_id(self.robots, rid, "robot")

    def object(self, oid: str) -> Object:
        return _by_id(self.objects, oid, "object")

    def goal(self, gid: str) -> Goal:
        return _by_id(self.goals, gid, "goal")


def _by_id(items, key, what):
    for it in items:
        if it.id == key:
            return it
    raise BadInput(f"unknown {what} id {key!r}; known: {', '.join(i.id for i in items) or 'none'}")

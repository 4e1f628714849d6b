"""Random MOCCT instances like the dissertation's §4.5.1 (3 m x 3 m open arena, F1 goal formula)."""

from __future__ import annotations

import numpy as np

from groundstation.scenario import Arena, Goal, Object, Robot, Scenario, Tail, Task

F1 = "forall o. PINK(o) & CYLINDER(o) -> AT(o, g1)"


def random_scenario(
    n: int,
    m: int = 2,
    seed: int = 0,
    size: float = 3.0,
    c1: int = 1,
    c2: int = 3,
    tail: float = 1.0,
    formula: str = F1,
    goals: int = 1,
    combine: str = "max",
    mode: str = "both",
    pink_fraction: float = 1.0,
) -> Scenario:
    """n objects and m robots uniformly in a size x size square (objects >= 0.2 m apart)."""
    rng = np.random.default_rng(seed)
    half = size / 2 - 0.1
    pts: list[np.ndarray] = []
    while len(pts) < n + m + goals:
        p = rng.uniform(-half, half, 2)
        if all(np.hypot(*(p - q)) >= 0.2 for q in pts):
            pts.append(p)
    n_pink = int(round(pink_fraction * n))
    objects = tuple(
        Object(id=f"o{i + 1}", pose=(float(pts[i][0]), float(pts[i][1]), 0.0),
               labels=("PINK", "CYLINDER") if i < n_pink else ("YELLOW", "CYLINDER"))
        for i in range(n)
    )
    robots = tuple(
        Robot(id=f"r{j + 1}", pose=(float(pts[n + j][0]), float(pts[n + j][1]), 0.0), tail=Tail(length=tail))
        for j in range(m)
    )
    gs = tuple(Goal(id=f"g{k + 1}", position=(float(pts[n + m + k][0]), float(pts[n + m + k][1])))
               for k in range(goals))
    task = Task(kind="multi", formula=formula, capacity_single=c1, capacity_pair=c2, combine=combine, mode=mode)
    return Scenario(name=f"random-n{n}-m{m}-s{seed}", arena=Arena(size=(size, size)), robots=robots,
                    objects=objects, goals=gs, task=task)


F3 = "0 < NUM(g2) & NUM(g2) < NUM(g1) & NUM(g3) = NUM(g1) + NUM(g2)"


def f3_family(n: int = 10, m: int = 4, seed: int = 0, size: float = 3.0, tail: float = 0.5,
              c1: int = 1, c2: int = 5) -> Scenario:
    """Issue 17's family (the dissertation's scenario-3 set-up, §4.5.4, at random): n objects and 3 goals
    uniformly in a size x size square, all m robots starting together on g1, formula F3, L = 0.5 m,
    C1 = 1, C2 = 5, mode both, COMBINE max."""
    sc = random_scenario(n, 1, seed=seed, size=size, c1=c1, c2=c2, tail=tail, formula=F3, goals=3)
    g1 = sc.goals[0].position
    robots = tuple(Robot(id=f"r{j + 1}", pose=(g1[0], g1[1], 0.0), tail=Tail(length=tail)) for j in range(m))
    return Scenario(name=f"f3-n{n}-m{m}-s{seed}", arena=sc.arena, robots=robots, objects=sc.objects,
                    goals=sc.goals, task=sc.task)

"""Random MOCCT instances like the dissertation's §4.5.1 (3 m x 3 m open arena, F1 goal formula)."""

from __future__ import annotations

from collections.abc import Callable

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


# ------------------------------------------------------------------ §4.5.1 instances a lab can execute
# Why a second generator: `random_scenario` is the planner's family (points only, all robots' tails
# free to lie anywhere); an instance the HIL (or a lab) *executes* also needs car bodies clear of each
# other and of the objects, every tail laid out straight behind its car inside the walls and off the
# objects and the other tails, and tails a single hook can buckle with (scenario_check.check_hook_tails).

LAB_SHAPES = ("F1", "F2", "F3", "split")
LAB_ARENA = 5.0            # the dissertation's lab (§4.5.3.1: 5 m x 5 m); the instance's region lies inside it
LAB_REGION = 3.0           # §4.5.1: 3 m x 3 m open regions
OBJECT_GAP = 0.35          # object centres apart: a 7.5 cm cylinder's hook (lock radius 0.233 m) passes its neighbours
GOAL_CLEAR = 0.60          # object centres this far from every goal centre (0.30 m radius): nothing starts delivered
GOAL_GAP = 1.0             # goal centres apart
CAR_OBJECT_GAP = 0.35      # a car's centre this far from every object centre
CAR_GAP = 0.47             # car centres apart (scenario_check.DEPOT_SPACING: two lock radii)
TAIL_CLEAR = 0.15          # a start tail this far from object centres, walls and other tails


def _seg_seg(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> float:
    """Distance between segments ab and cd (sampled; exact enough at 1 cm)."""
    ts = np.linspace(0.0, 1.0, 41)
    p = a + ts[:, None] * (b - a)
    q = c + ts[:, None] * (d - c)
    return float(np.min(np.hypot(*(p[:, None, :] - q[None, :, :]).transpose(2, 0, 1))))


def _point_seg(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
    return float(np.hypot(*(p - a - t * ab)))


def _formula(shape: str, n: int, rng: np.random.Generator) -> tuple[str, list[tuple[str, ...]], int, str]:
    """(formula, per-object labels, number of goals, COMBINE) of one of the shipped formula shapes."""
    cyl = "CYLINDER"
    if shape == "F1":                     # paper_fig4_6: every pink cylinder to g1
        p = int(rng.integers((n + 1) // 2, n + 1))
        labels = [("PINK", cyl)] * p + [("YELLOW", cyl)] * (n - p)
        return "forall o. PINK(o) & CYLINDER(o) -> AT(o, g1)", labels, 1, "max"
    if shape == "F2":                     # paper_f2 / f2b (eq 4.11): k objects at g1, at least j of them pink
        p = int(rng.integers(2, n))
        k = int(rng.integers(3, min(n, 5) + 1))
        j = int(rng.integers(1, min(p, k) + 1))
        labels = [("PINK", cyl)] * p + [("YELLOW", cyl)] * (n - p)
        return f"NUM(g1) = {k} & COUNT(o: PINK(o) & AT(o, g1)) >= {j}", labels, 1, "sum"
    if shape == "F3":                     # paper_f3 (eq 4.12), all pink
        return "0 < NUM(g2) & NUM(g2) < NUM(g1) & NUM(g3) = NUM(g1) + NUM(g2)", [("PINK", cyl)] * n, 3, "max"
    if shape == "split":                  # paper_split: a blue group to g1, two named objects to g2 and g3
        b = int(rng.integers(2, min(4, n - 2) + 1))
        labels = [("BLUE", cyl)] * b + [("PINK", cyl)] * 2 + [("YELLOW", cyl)] * (n - b - 2)
        return (f"(forall o. BLUE(o) -> AT(o, g1)) & AT(o{b + 1}, g2) & AT(o{b + 2}, g3)", labels, 3, "max")
    raise ValueError(f"unknown formula shape {shape!r}; one of {', '.join(LAB_SHAPES)}")


def lab_instance(seed: int, *, n: int | tuple[int, int] = (6, 10), m: int | tuple[int, int] = (2, 4),
                 shapes: tuple[str, ...] = LAB_SHAPES, tail: float = 1.0, tail_mass: float | None = None,
                 c1: int = 1, c2: int = 3, region: float = LAB_REGION, arena: float = LAB_ARENA,
                 tries: int = 400) -> Scenario:
    """One §4.5.1 random instance, executable: seeded (the same seed, the same instance).

    n objects (7.5 cm, 30 g cylinders) and m cars uniformly in a `region` x `region` square centred in
    the `arena` x `arena` lab (a range (lo, hi) draws n, m uniformly, both ends included), with one of
    the shipped formula shapes (F1 = paper_fig4_6, F2 = paper_f2, F3 = paper_f3, split = paper_split)
    and its goals (one or three) in the region. §4.5.1's C1 = 1, C2 = 3 and L = 1 m by default; the
    tail's mass is the shipped 50 g per metre. Placement rules: the module's constants above. The
    result passes `scenario_check.check_scenario` and `check_hook_tails` (asserted, so a rule change
    that breaks it is caught here, not on the floor)."""
    from groundstation.scenario_check import DEPOT_SPACING, check_hook_tails, check_scenario

    rng = np.random.default_rng(seed)
    nn = n if isinstance(n, int) else int(rng.integers(n[0], n[1] + 1))
    mm = m if isinstance(m, int) else int(rng.integers(m[0], m[1] + 1))
    if not shapes or any(s not in LAB_SHAPES for s in shapes):
        raise ValueError(f"shapes must be a non-empty subset of {', '.join(LAB_SHAPES)}, got {shapes!r}")
    if nn < 6 and "F3" in shapes:
        raise ValueError("F3 needs n >= 6 (0 < NUM(g2) < NUM(g1), NUM(g3) = NUM(g1) + NUM(g2))")
    shape = shapes[int(rng.integers(len(shapes)))]
    formula, labels, n_goals, combine = _formula(shape, nn, rng)
    half, wall = region / 2, arena / 2
    size, car_len, attach = 0.075, 0.22, 0.02       # cylinder radius, car length, tail pin slack
    mass = round(0.05 * tail, 4) if tail_mass is None else tail_mass
    for _ in range(tries):
        goals: list[np.ndarray] = []
        objs: list[np.ndarray] = []
        cars: list[tuple[np.ndarray, float, np.ndarray, np.ndarray]] = []   # centre, heading, tail root, tail end
        ok = True
        for _g in range(n_goals):
            p = _draw(rng, half - 0.3, lambda q, gs=goals: all(np.hypot(*(q - g)) >= GOAL_GAP for g in gs))
            ok = ok and p is not None
            if p is None:
                break
            goals.append(p)
        for _o in range(nn if ok else 0):
            p = _draw(rng, half - size, lambda q, os=objs, gs=goals: all(np.hypot(*(q - o)) >= OBJECT_GAP for o in os)
                      and all(np.hypot(*(q - g)) >= GOAL_CLEAR for g in gs))
            if p is None:
                ok = False
                break
            objs.append(p)
        for _c in range(mm if ok else 0):
            car = _draw_car(rng, half, wall, tail, car_len / 2 + attach, objs, goals, cars, size)
            if car is None:
                ok = False
                break
            cars.append(car)
        if ok:
            break
    else:
        raise ValueError(f"no placement for n={nn}, m={mm} in a {region:g} m region after {tries} tries")
    objects = tuple(Object(id=f"o{i + 1}", pose=(round(float(p[0]), 3), round(float(p[1]), 3), 0.0),
                           shape="cylinder", size=size, mass=0.030, labels=labels[i]) for i, p in enumerate(objs))
    robots = tuple(Robot(id=f"r{j + 1}", pose=(round(float(c[0]), 3), round(float(c[1]), 3), round(th, 4)),
                         tail=Tail(length=tail, mass=mass)) for j, (c, th, _, _) in enumerate(cars))
    gs = tuple(Goal(id=f"g{k + 1}", position=(round(float(p[0]), 3), round(float(p[1]), 3)), radius=0.30)
               for k, p in enumerate(goals))
    task = Task(kind="multi", formula=formula, capacity_single=c1, capacity_pair=c2, combine=combine, mode="both")
    sc = Scenario(name=f"lab-{shape}-n{nn}-m{mm}-s{seed}", arena=Arena(size=(arena, arena)), robots=robots,
                  objects=objects, goals=gs, task=task, seed=seed)
    assert CAR_GAP >= DEPOT_SPACING - 1e-9
    check_scenario(sc, "")
    check_hook_tails(sc, "")
    return sc


def _draw(rng: np.random.Generator, half: float, fits: Callable[[np.ndarray], bool],
          tries: int = 200) -> np.ndarray | None:
    for _ in range(tries):
        p = rng.uniform(-half, half, 2)
        if fits(p):
            return p
    return None


def _draw_car(rng: np.random.Generator, half: float, wall: float, tail: float, back: float,
              objs: list[np.ndarray], goals: list[np.ndarray],
              cars: list[tuple[np.ndarray, float, np.ndarray, np.ndarray]], size: float,
              tries: int = 300) -> tuple[np.ndarray, float, np.ndarray, np.ndarray] | None:
    """A car pose in the region (any heading) whose body and straight start tail fit the rules."""
    lim = wall - TAIL_CLEAR
    for _ in range(tries):
        c = rng.uniform(-half + 0.15, half - 0.15, 2)
        th = float(rng.uniform(-np.pi, np.pi))
        u = np.array([np.cos(th), np.sin(th)])
        root, end = c - back * u, c - (back + tail) * u
        if np.any(np.abs(end) > lim):
            continue
        if any(np.hypot(*(c - o)) < CAR_OBJECT_GAP for o in objs) or any(np.hypot(*(c - g)) < GOAL_CLEAR
                                                                         for g in goals):
            continue
        if any(_point_seg(o, root, end) < size + TAIL_CLEAR for o in objs):
            continue
        if any(np.hypot(*(c - k[0])) < CAR_GAP or _seg_seg(root, end, k[2], k[3]) < TAIL_CLEAR
               or _point_seg(k[0], root, end) < 0.15 or _point_seg(c, k[2], k[3]) < 0.15 for k in cars):
            continue
        return c, th, root, end
    return None

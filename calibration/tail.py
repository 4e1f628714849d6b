"""Tail design and towing capacity: the practitioner's guideline of Kim 2017, §4.6.3 (eqs 4.13-4.16).

Three conditions decide whether a robot (C1) or a conjoined pair (C2) can tow a set of objects:

- (4.13) force:      F_r >= F_t + F_o, with F_t = mu_t * m_t * L * g (m_t = tail mass per unit
  length, so F_t = mu_t * tail mass * g) and F_o = mu_o * M_o * g (M_o = total object mass);
- (4.14) length:     L >= d_o + d_r, d_o = perimeter of the (convex hull of the) towed objects,
  d_r = the extra length the robot's own extent needs to surround and release them;
- (4.15) curvature:  L >= 2 pi kappa, kappa = radius of the smallest circle the tail can bend to
  (0 for a chain, as in the dissertation's experiments).

For a pair (§4.6.3, after 4.14): F_r is for two robots (twice the weaker robot's force, "let the
total dragging force be double that of r_j's"), F_t for two tails, L = L_i + L_j, d_o the convex
hull of the cluster and d_r for two robots (d_ri + d_rj); the curvature condition becomes
(4.16) L >= 2 pi (w_i kappa_i + w_j kappa_j) with w_i = L_i / (L_i + L_j).

At a fixed linear density m_t, 4.13 bounds the tail length from above and 4.14/4.15 from below.
(The dissertation's prose names the two the other way round; the inequalities are what count.)
Capacities as object counts (scenario `[task] capacity`) are the largest k for which the
worst-case k objects (heaviest, largest) satisfy every condition, clustered compactly.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull

from groundstation.errors import BadInput

G = 9.81


def car_extent() -> float:
    """d_r of eq 4.14 for the shipped car (m): the tail a single hook spends before its loop round the object.

    Why a default and not 0: the car (0.22 m long) winds round the object at its steering-lock circle
    (0.233 m), so its tail pin stays sqrt(0.233^2 + 0.11^2) - 0.075 = 0.18 m off a 7.5 cm cylinder's
    surface and the end can only reach its own tail when L >= perimeter + 0.13 m (measured in the HIL
    world, calibration/README.md "Tow per tail length"; `groundstation.mocct.recipes.HOOK_REACH`, the
    value `tailbot sim`/`run` refuse shorter single-hook tails by). With d_r = 0 the guideline admitted a
    0.47 m tail for that cylinder, which never hooks. A lab with another car measures its own and passes
    `--robot-extent`."""
    from groundstation.mocct.recipes import HOOK_REACH

    return HOOK_REACH


@dataclass(frozen=True)
class TailRobot:
    """One robot with its tail: force F_r (N), tail length L (m), tail mass (kg), mu_t, kappa (m), d_r (m)."""

    force: float
    length: float = 0.70
    mass: float = 0.035
    mu: float = 0.5952
    kappa: float = 0.0
    extent: float = 0.0

    @property
    def tail_friction(self) -> float:
        """F_t = mu_t m_t L g (eq 4.13)."""
        return self.mu * (self.mass / self.length) * self.length * G


@dataclass(frozen=True)
class Item:
    """An object to tow: mass (kg) and the perimeter (m) the tail must wrap (its convex hull)."""

    mass: float
    perimeter: float

    @property
    def radius(self) -> float:
        """Radius of the disc with this perimeter (used to pack clusters)."""
        return self.perimeter / (2 * math.pi)


@dataclass(frozen=True)
class Check:
    """The conditions for one robot or one pair and one set of objects, with their margins."""

    who: str                 # "single" (C1) or "pair" (C2)
    objects: int
    force_robot: float       # F_r (N)
    force_tail: float        # F_t (N)
    force_objects: float     # F_o (N)
    length: float            # L (m)
    perimeter: float         # d_o (m)
    extent: float            # d_r (m)
    curvature_length: float  # 2 pi kappa (or 4.16's weighted form) (m)
    force_ok: bool           # eq 4.13
    length_ok: bool          # eq 4.14
    curvature_ok: bool       # eq 4.15 / 4.16

    @property
    def holds(self) -> bool:
        return self.force_ok and self.length_ok and self.curvature_ok


def shape_perimeter(shape: str, size: float) -> float:
    """Convex-hull perimeter of a scenario object (size = radius, or circumradius for polygons)."""
    if shape == "cylinder":
        return 2 * math.pi * size
    n = {"square": 4, "triangle": 3, "star": 5}.get(shape)      # a star's hull is its outer pentagon
    if n is None:
        raise BadInput(f"object shape {shape!r} is unknown; use cylinder, square, triangle or star")
    return 2 * n * size * math.sin(math.pi / n)


def cluster_perimeter(items: list[Item]) -> float:
    """d_o: one object's own perimeter, or the hull of k discs (the largest radius) packed hexagonally.

    The k lattice points nearest a disc centre are taken (a compact cluster as a pair would
    gather it); the hull of discs of radius r is the hull of their centres plus 2 pi r.
    """
    if not items:
        return 0.0
    if len(items) == 1:
        return items[0].perimeter
    r = max(it.radius for it in items)
    k = len(items)
    m = int(math.ceil(math.sqrt(k))) + 2
    pts = [(2 * r * (i + 0.5 * j), 2 * r * (math.sqrt(3) / 2) * j) for i in range(-m, m + 1) for j in range(-m, m + 1)]
    pts.sort(key=lambda p: (round(math.hypot(*p) / r, 9), math.atan2(p[1], p[0]) % (2 * math.pi)))
    c = np.array(pts[:k])
    if k == 2:
        hull_len = 2 * float(np.linalg.norm(c[1] - c[0]))
    else:
        hull = ConvexHull(c)
        v = c[hull.vertices]
        hull_len = float(np.sum(np.linalg.norm(v - np.roll(v, 1, axis=0), axis=1)))
    return hull_len + 2 * math.pi * r


def check_single(robot: TailRobot, items: list[Item], mu_o: float) -> Check:
    """C1 for one robot towing `items` (eqs 4.13, 4.14, 4.15)."""
    f_o = mu_o * sum(it.mass for it in items) * G
    d_o = cluster_perimeter(items)
    curv = 2 * math.pi * robot.kappa
    return Check("single", len(items), robot.force, robot.tail_friction, f_o, robot.length, d_o, robot.extent,
                 curv, robot.force >= robot.tail_friction + f_o, robot.length >= d_o + robot.extent,
                 robot.length >= curv)


def check_pair(ri: TailRobot, rj: TailRobot, items: list[Item], mu_o: float) -> Check:
    """C2 for a conjoined pair (4.13/4.14 for two robots and two tails, and 4.16)."""
    f_r = 2 * min(ri.force, rj.force)
    f_t = ri.tail_friction + rj.tail_friction
    f_o = mu_o * sum(it.mass for it in items) * G
    length = ri.length + rj.length
    d_o = cluster_perimeter(items)
    d_r = ri.extent + rj.extent
    wi, wj = ri.length / length, rj.length / length
    curv = 2 * math.pi * (wi * ri.kappa + wj * rj.kappa)
    return Check("pair", len(items), f_r, f_t, f_o, length, d_o, d_r, curv, f_r >= f_t + f_o,
                 length >= d_o + d_r, length >= curv)


def worst_case(items: list[Item], k: int) -> list[Item]:
    """k objects, each as heavy as the k heaviest and as large as the k largest (repeating the worst)."""
    masses = sorted((it.mass for it in items), reverse=True)
    perims = sorted((it.perimeter for it in items), reverse=True)
    return [Item(masses[min(i, len(masses) - 1)], perims[min(i, len(perims) - 1)]) for i in range(k)]


def capacity(check: Any, items: list[Item], max_count: int) -> int:
    """Largest k <= max_count whose worst-case k objects pass `check` (0: not even one)."""
    best = 0
    for k in range(1, max_count + 1):
        if not check(worst_case(items, k)).holds:
            break
        best = k
    return best


def length_range(robot: TailRobot, items: list[Item], mu_o: float) -> tuple[float, float]:
    """Admissible single-robot tail length at the tail's linear density: [max(4.14, 4.15), 4.13]."""
    density = robot.mass / robot.length
    lo = max(cluster_perimeter(items) + robot.extent, 2 * math.pi * robot.kappa)
    f_o = mu_o * sum(it.mass for it in items) * G
    hi = (robot.force - f_o) / (robot.mu * density * G)
    return lo, hi


def pair_length_range(ri: TailRobot, rj: TailRobot, items: list[Item], mu_o: float) -> tuple[float, float]:
    """Admissible length of each of two equal tails in a pair, at robot i's tail density."""
    density = ri.mass / ri.length
    lo = max((cluster_perimeter(items) + ri.extent + rj.extent) / 2, math.pi * (ri.kappa + rj.kappa))
    f_o = mu_o * sum(it.mass for it in items) * G
    hi = (2 * min(ri.force, rj.force) - f_o) / (2 * ri.mu * density * G)
    return lo, hi


@dataclass(frozen=True)
class Guideline:
    single: Check
    pair: Check
    single_range: tuple[float, float]
    pair_range: tuple[float, float]
    capacity_single: int
    capacity_pair: int
    max_mass_single: float     # kg, from 4.13 alone
    max_mass_pair: float

    def toml(self) -> str:
        """A `[task]` snippet for a scenario (capacities as object counts)."""
        lines = ["[task]"]
        if self.capacity_single >= 1 and self.capacity_pair >= 1:
            lines.append(f"capacity = {{ single = {self.capacity_single}, pair = {self.capacity_pair} }}")
        elif self.capacity_pair >= 1:
            lines.append("# a single robot cannot tow even one object (C1 fails): use pairs only")
            lines.append(f'capacity = {{ single = 1, pair = {self.capacity_pair} }}')
            lines.append('mode = "pair"')
        else:
            lines.append("# neither a robot nor a pair can tow one object: change the tail (see the report)")
        return "\n".join(lines) + "\n"


def guideline(ri: TailRobot, rj: TailRobot, items: list[Item], mu_o: float, max_count: int = 20) -> Guideline:
    """Everything §4.6.3 tells a practitioner about this robot, tail and objects."""
    if not items:
        raise BadInput("no objects given; pass --object MASS:PERIMETER (kg:m) or --scenario")
    return Guideline(
        single=check_single(ri, items, mu_o), pair=check_pair(ri, rj, items, mu_o),
        single_range=length_range(ri, items, mu_o), pair_range=pair_length_range(ri, rj, items, mu_o),
        capacity_single=capacity(lambda s: check_single(ri, s, mu_o), items, max_count),
        capacity_pair=capacity(lambda s: check_pair(ri, rj, s, mu_o), items, max_count),
        max_mass_single=max(0.0, (ri.force - ri.tail_friction) / (mu_o * G)),
        max_mass_pair=max(0.0, (2 * min(ri.force, rj.force) - ri.tail_friction - rj.tail_friction) / (mu_o * G)))


# ------------------------------------------------------------------------------------------ CLI


def register(sub: Any) -> None:
    """`tailbot calibrate tail ...`."""
    p = sub.add_parser("tail", help="check a tail design and compute towing capacities (Kim 2017 §4.6.3)",
                       description="Check conditions C1 (one robot) and C2 (a conjoined pair) of Kim 2017 "
                                   "eqs 4.13-4.16 for the given robot force, tail and objects; report the "
                                   "admissible tail length and the capacities to put in a scenario's [task].")
    p.add_argument("--force", type=float, required=True, help="robot dragging force F_r (N)")
    p.add_argument("--partner-force", type=float, help="the pair partner's force (N; default: same robot)")
    p.add_argument("--tail-length", type=float, help="tail length L (m; default 0.70 or the scenario's)")
    p.add_argument("--tail-mass", type=float, help="tail mass (kg; default 0.035 or the scenario's)")
    p.add_argument("--mu-tail", type=float, default=0.5952, help="tail-floor friction coefficient mu_t")
    p.add_argument("--mu-object", type=float, default=0.6655, help="object-floor friction coefficient mu_o")
    p.add_argument("--kappa", type=float, default=0.0, help="smallest bend radius of the tail (m; 0 = chain)")
    p.add_argument("--robot-extent", type=float, default=None,
                   help="d_r: extra tail length the robot's extent needs to surround/release (m; default "
                        f"{car_extent():g}, measured for the shipped car winding at steering lock; 0 = a point robot)")
    p.add_argument("--object", action="append", default=[], metavar="MASS:PERIMETER",
                   help="an object, mass kg : wrapped perimeter m (repeatable)")
    p.add_argument("--scenario", help="take objects (and tail) from a scenario file")
    p.add_argument("--max-count", type=int, default=20, help="largest capacity to try (default 20)")
    p.add_argument("--toml", metavar="FILE", help="also write the [task] snippet to FILE")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.set_defaults(func=_cmd_tail)


def _positive(name: str, v: float | None, allow_zero: bool = False) -> None:
    if v is None:
        return
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise BadInput(f"{name} is {v}; it must be a finite number {'>= 0' if allow_zero else '> 0'}")


def _cmd_tail(args: argparse.Namespace) -> int:
    items: list[Item] = []
    length, mass = 0.70, 0.035
    if args.scenario:
        from groundstation.scenario import load_scenario

        sc = load_scenario(args.scenario)
        items = [Item(o.mass, shape_perimeter(o.shape, o.size)) for o in sc.objects]
        if sc.robots:
            length, mass = sc.robots[0].tail.length, sc.robots[0].tail.mass
    for spec in args.object:
        try:
            m_s, p_s = spec.split(":")
            items.append(Item(float(m_s), float(p_s)))
        except ValueError as exc:
            raise BadInput(f"--object {spec!r}: write MASS:PERIMETER in kg and m, e.g. 0.030:0.471") from exc
    extent = car_extent() if args.robot_extent is None else args.robot_extent
    length = args.tail_length if args.tail_length is not None else length
    mass = args.tail_mass if args.tail_mass is not None else mass
    for name, v, zero in (("--force", args.force, False), ("--partner-force", args.partner_force, False),
                          ("--tail-length", length, False), ("--tail-mass", mass, False),
                          ("--mu-tail", args.mu_tail, True), ("--mu-object", args.mu_object, True),
                          ("--kappa", args.kappa, True), ("--robot-extent", extent, True)):
        _positive(name, v, zero)
    for it in items:
        _positive("object mass", it.mass, True)
        _positive("object perimeter", it.perimeter)
    if args.max_count < 1:
        raise BadInput(f"--max-count is {args.max_count}; it must be at least 1")
    ri = TailRobot(args.force, length, mass, args.mu_tail, args.kappa, extent)
    rj = TailRobot(args.partner_force or args.force, length, mass, args.mu_tail, args.kappa, extent)
    g = guideline(ri, rj, items, args.mu_object, args.max_count)
    snippet = g.toml()
    if args.toml:
        Path(args.toml).write_text(snippet, encoding="utf-8")
    if args.json:
        doc = {"single": {**asdict(g.single), "holds": g.single.holds},
               "pair": {**asdict(g.pair), "holds": g.pair.holds},
               "single_length_range_m": list(g.single_range), "pair_length_range_m": list(g.pair_range),
               "capacity": {"single": g.capacity_single, "pair": g.capacity_pair},
               "max_mass_kg": {"single": g.max_mass_single, "pair": g.max_mass_pair}, "toml": snippet}
        print(json.dumps(doc))
        return 0
    for c, rng in ((g.single, g.single_range), (g.pair, g.pair_range)):
        name = "C1 (one robot)" if c.who == "single" else "C2 (a pair)"
        print(f"{name} with all {c.objects} object(s): {'holds' if c.holds else 'FAILS'}")
        print(f"  4.13 force      F_r {c.force_robot:.4f} N >= F_t {c.force_tail:.4f} + F_o {c.force_objects:.4f}"
              f" N: {'ok' if c.force_ok else 'no'}")
        print(f"  4.14 length     L {c.length:.4f} m >= d_o {c.perimeter:.4f} + d_r {c.extent:.4f} m: "
              f"{'ok' if c.length_ok else 'no'}")
        print(f"  4.15 curvature  L {c.length:.4f} m >= {c.curvature_length:.4f} m: "
              f"{'ok' if c.curvature_ok else 'no'}")
        ok = rng[0] <= rng[1]
        each = "" if c.who == "single" else " each"
        print(f"  admissible tail length{each}: {rng[0]:.4f} .. {rng[1]:.4f} m" + ("" if ok else " (empty!)"))
    print(f"capacity (worst-case object counts): single {g.capacity_single}, pair {g.capacity_pair}; "
          f"force-only mass limit {g.max_mass_single:.4f} / {g.max_mass_pair:.4f} kg")
    print(snippet, end="")
    return 0

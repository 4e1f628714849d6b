"""Cars that move at once must not meet: a joint step's compiled actions checked against each other in
space and time, and a unit that would meet another sent in a later wave (it waits).

Why: MOCCT's units of one step run concurrently and the dissertation assumes obstacle-free paths
(§4.6.1); on a floor two cars whose transits or transfers cross at about the same moment collide (car
bodies collide in the HIL; a lab's do too). The recipes keep a car's path off parked cars
(actions._clearance), not off cars that are driving. Each car's nominal path (protocol.motion
samples) is timed at the script's segment speeds; two cars conflict when they pass within
`CAR_CLEAR` of each other less than `TIME_WINDOW` apart (tracking, winding and stalls shift the
timing by seconds, hence a wide window), or when one drives within `CAR_CLEAR` of a car that stands
still meanwhile (within `PARKED_CLEAR`: at its start before its own turn, at its end after it).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any, Protocol, TypeVar

import numpy as np

from groundstation.fleet import scripts as FS
from groundstation.geometry import Pose


class Staged(Protocol):
    """What stagger reads of a compiled action (fleet.actions.CompiledAction): its scripts per car, its
    wave and whether it is compiled again at dispatch; a Protocol so this module needs no import of
    actions.py, which calls it."""

    scripts: dict[str, FS.Compiled]
    wave: int
    source: Any


CompiledAction = TypeVar("CompiledAction", bound=Staged)

CAR_CLEAR = 0.40       # m between two driving cars' centres: a 0.22 m car length plus 0.18 m for tracking
PARKED_CLEAR = 0.30    # m from a standing car's centre: two 0.127 m circumradii plus 5 cm (tracking)
TIME_WINDOW = 3.0      # s: the same spot this close in time is a meeting (a car leaves a spot at 0.3-0.4 m/s)
SAMPLE = 0.05          # m between path samples


def timed_path(start: Pose, scripts: Sequence[FS.Compiled], default_speed: float = 0.3) -> np.ndarray:
    """(t, x, y) samples of one car running `scripts` one after another from `start` at nominal speed."""
    out: list[tuple[float, float, float]] = [(0.0, start[0], start[1])]
    t, pose = 0.0, start
    for comp in scripts:
        p = pose
        for seg in comp.script.segments:
            pts = FS.sample_script(p, type(comp.script)(comp.script.script_id, [seg]), SAMPLE)
            v = abs(seg.speed) if abs(seg.speed) > 0.05 else default_speed
            if len(pts) > 1:
                d = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts[:, :2], axis=0).T))])
                out.extend((t + float(s) / v, float(x), float(y)) for s, (x, y) in zip(d[1:], pts[1:, :2], strict=True))
                t += float(d[-1]) / v
                p = (float(pts[-1, 0]), float(pts[-1, 1]), float(pts[-1, 2]))
        if comp.poses:
            pose = comp.poses[-1]
    return np.asarray(out, float)


def meets(a: np.ndarray, b: np.ndarray, clear: float = CAR_CLEAR, window: float = TIME_WINDOW) -> bool:
    """Do two timed paths pass within `clear` of each other less than `window` seconds apart?"""
    d = np.hypot(a[:, None, 1] - b[None, :, 1], a[:, None, 2] - b[None, :, 2])
    close = d < clear
    if not close.any():
        return False
    dt = np.abs(a[:, None, 0] - b[None, :, 0])
    return bool((close & (dt < window)).any())


def intrusion(a: np.ndarray, spot: Pose, clear: float = PARKED_CLEAR) -> float:
    """How far (m) inside `clear` of a car standing at `spot` a timed path comes after its start (0: clear)."""
    d = np.hypot(a[1:, 1] - spot[0], a[1:, 2] - spot[1])
    return float(max(clear - d.min(), 0.0)) if len(d) else 0.0


def passes(a: np.ndarray, spot: Pose, clear: float = PARKED_CLEAR) -> bool:
    """Does a timed path (after its start) come within `clear` of a car standing at `spot`?"""
    d = np.hypot(a[1:, 1] - spot[0], a[1:, 2] - spot[1])
    return bool(len(d) and d.min() < clear)


def _units(acts: Sequence[CompiledAction]) -> list[set[str]]:
    """Cars that act together (a two-car action joins them), as disjoint sets."""
    units: list[set[str]] = []
    for ca in acts:
        cars = set(ca.scripts)
        hit = [u for u in units if u & cars]
        for u in hit:
            units.remove(u)
            cars |= u
        units.append(cars)
    return units


def stagger(acts: list[CompiledAction], start: Mapping[str, Pose]) -> list[CompiledAction]:
    """Give each unit of a step the first turn in which it meets no other car; returns the actions with
    their `wave` set (unchanged when nothing meets). A step's own waves (two cars delivering into one
    goal in turn) keep their order inside each turn; two such cars that meet run one whole transfer
    after the other.

    Steps with deferred recompiles (StepContext.recompile_pair) are left alone."""
    if not acts or any(ca.source is not None for ca in acts):
        return acts
    units = _units(acts)
    if len(units) < 2:
        return acts
    paths: list[dict[str, np.ndarray]] = []
    openings: list[dict[str, np.ndarray]] = []       # a unit's wave-0 part (before any delivery in turn)
    for u in units:
        per: dict[str, np.ndarray] = {}
        op: dict[str, np.ndarray] = {}
        for car in u:
            per[car] = timed_path(start[car], [ca.scripts[car] for ca in acts if car in ca.scripts])
            op[car] = timed_path(start[car], [ca.scripts[car] for ca in acts if car in ca.scripts and ca.wave == 0])
        paths.append(per)
        openings.append(op)
    staged = [any(ca.wave > 0 for ca in acts if set(ca.scripts) & u) for u in units]
    first = [{c: (float(p[0, 1]), float(p[0, 2]), 0.0) for c, p in per.items()} for per in paths]
    last = [{c: (float(p[-1, 1]), float(p[-1, 2]), 0.0) for c, p in per.items()} for per in paths]

    def hits(per: dict[str, np.ndarray], spots: Mapping[str, Pose]) -> bool:
        return any(passes(p, s) for p in per.values() for s in spots.values())

    n = len(paths)

    def depth(per: dict[str, np.ndarray], spots: Mapping[str, Pose]) -> float:
        """How far inside PARKED_CLEAR of the standing cars at `spots` a unit's paths come (0: clear)."""
        return max((intrusion(p, s) for p in per.values() for s in spots.values()), default=0.0)

    same: dict[tuple[int, int], bool] = {}       # (i, j): i and j may not move at once
    after: dict[tuple[int, int], float] = {}     # (i, j): how badly i moving after j meets j's end / i's start
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            # two cars delivering in turn already wait for each other after wave 0: their openings count
            mine, theirs = (openings[i], openings[j]) if staged[i] and staged[j] else (paths[i], paths[j])
            same[i, j] = any(meets(p, q) for p in mine.values() for q in theirs.values())
            # deliveries into one goal: offset sides, drive-off (actions.py)
            after[i, j] = 0.0 if staged[i] and staged[j] else depth(paths[i], last[j]) + depth(paths[j], first[i])

    def cost(i: int, w: int, wave_of: dict[int, int]) -> float:
        """0: unit i can take turn w; inf: it would move with a unit it meets; else the intrusion it causes."""
        c = 0.0
        for j, wj in wave_of.items():
            if wj == w and same[i, j]:
                return math.inf
            c += after[i, j] if wj < w else after[j, i] if wj > w else 0.0
        return c

    def assign(order: Sequence[int]) -> tuple[float, int, dict[int, int]]:
        """Greedy turns in this order: each unit its first clear turn, else the turn that intrudes least;
        (total intrusion, turns used, turn of each unit)."""
        wave_of: dict[int, int] = {}
        total = 0.0
        for i in order:
            costs = [cost(i, w, wave_of) for w in range(n)]
            w = next((w for w, c in enumerate(costs) if c == 0.0), None)
            if w is None:
                w = int(np.argmin(costs))
            total += costs[w]
            wave_of[i] = w
        return total, 1 + max(wave_of.values()), wave_of

    # the order matters (a unit given the first turn can drive through a car that would have left had it
    # gone first: random instance seed 13, r1's u- passed 0.14 m from r2 waiting at its start), and some
    # steps have no order that keeps every standing car clear (each car's path passes the other's start):
    # every order of up to five units, the least intrusion first, then the fewest turns, then as listed
    orders = itertools.permutations(range(n)) if n <= 5 else iter([tuple(range(n))])
    best = min((assign(o) for o in orders), key=lambda r: (round(r[0], 6), r[1]))
    wave_of = [best[2][i] for i in range(n)]
    if not any(wave_of):
        return acts
    inner = 1 + max(ca.wave for ca in acts)
    car_turn = {c: wave_of[i] for i, u in enumerate(units) for c in u}
    return [replace(ca, wave=car_turn[next(iter(ca.scripts))] * inner + ca.wave) for ca in acts]


def waves_needed(acts: Sequence[CompiledAction]) -> int:
    """How many waves a compiled step runs in (for reports and tests)."""
    return 1 + max((ca.wave for ca in acts), default=0) if acts else 0


"""Which primitives can start from an object beside walls and obstacles, in which push directions, and
why the others cannot (Kim 2017 §3.7.3, Figures 3.21-3.23).

Why: an object pressed against a wall or standing in a corner admits only some push directions of
each primitive, and the planner used to say only "none of 1 tree nodes reached the goal". A
primitive is judged by what it sweeps, with the same checks the tree builder (rrt NEW_STATE) applies:
the object's path, the car's poses and paths (lead-in / run-up, the wrap, wind or lock circle, the
drag line, the Dubins u- from where the car is) and the chain's sweep from the car's circle to the
object. Evaluated over a ring of push directions, the result reads as the approach that fits (the
strike circle beside the wall, the whip along it) or as the check that rules a primitive out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundstation.planning import dubins, sweep, walls
from groundstation.planning.geometry import Workspace
from groundstation.planning.models import Model, rotate
from groundstation.planning.rrt import Action, path_free

# (name, what passes), in the order they are applied
CHECKS: tuple[tuple[str, str], ...] = (
    ("object path", "the object's nominal path keeps its margin (an object at a wall may leave it or slide "
                    "along it, not go into it)"),
    ("approach pose", "the car's pose at the end of the Dubins u- fits"),
    ("car path", "the car's lead-in / run-up, its wrap, wind or lock circle and its drag line fit"),
    ("rest pose", "the car's predicted pose after the primitive fits"),
    ("chain sweep", "the chain reaches the object from the car's circle through free space"),
    ("u- Dubins path", "a Dubins path from the car to the approach pose fits (the shortest word that does), "
                       "checked every 0.1 m"),
)


@dataclass(frozen=True)
class Applicability:
    """One action over a ring of push directions: which checks each direction passes."""

    label: str                          # the action's label (U2; U2+ = the mirrored sense)
    phi: np.ndarray                     # push directions, rad (arena frame)
    passed: dict[str, np.ndarray]       # check name -> bool per direction, in CHECKS order

    @property
    def ok(self) -> np.ndarray:
        return np.logical_and.reduce(list(self.passed.values()))

    def windows(self) -> list[tuple[float, float]]:
        """The contiguous ranges of push directions (degrees, lo <= hi, lo in [0, 360)) that pass every check."""
        ok = self.ok
        n = ok.size
        if not ok.any():
            return []
        if ok.all():
            return [(0.0, 360.0)]
        step = 360.0 / n
        first = int(np.flatnonzero(~ok)[0])         # start scanning just after a failing direction
        out: list[tuple[float, float]] = []
        run: int | None = None
        for j in range(first + 1, first + n + 1):
            i = j % n
            if ok[i] and run is None:
                run = j
            elif not ok[i] and run is not None:
                out.append(((run % n) * step, (run % n) * step + (j - 1 - run) * step))
                run = None
        return sorted(out)

    def funnel(self) -> list[tuple[str, int]]:
        """(check, directions still passing after it), applying the checks in order."""
        left = np.ones(self.phi.size, bool)
        out = []
        for name, _ in CHECKS:
            if name in self.passed:
                left &= self.passed[name]
                out.append((name, int(left.sum())))
        return out

    def blocker(self) -> str | None:
        """The first check after which no direction is left (None when some direction passes)."""
        for name, left in self.funnel():
            if left == 0:
                return name
        return None

    def describe(self) -> str:
        """'U2: 58 of 360 directions, 310-4°' or 'U1: car path rules out the last 175 of 360 directions
        (object path 187, approach pose 175, car path 0)'."""
        n = self.phi.size
        ws = self.windows()
        if ws:
            spans = ", ".join(f"{lo:.0f}-{hi % 360:.0f}°" for lo, hi in ws)
            return f"{self.label}: {int(self.ok.sum())} of {n} directions, {spans}"
        steps = self.funnel()
        name = self.blocker()
        before = n
        for nm, left in steps:
            if nm == name:
                break
            before = left
        trail = ", ".join(f"{nm} {left}" for nm, left in steps[: [s[0] for s in steps].index(name) + 1])
        return f"{self.label}: {name} rules out the last {before} of {n} directions ({trail})"


def assess(ws: Workspace, model: Model, actions: tuple[Action, ...], obj, robot=None, *,
           object_margin: float = 0.05, robot_margin: float = 0.10, n: int = 360,
           wall_slide: bool = True) -> list[Applicability]:
    """Each action's checks over `n` push directions from the object pose `obj` (x, y, theta), with the
    car at `robot` (x, y, heading; None: the u- Dubins path is not checked). U0 uses the middle of its
    travel range. The margins are the tree's (TreeConfig.obstacle_margin, robot_margin)."""
    phi = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    o = np.broadcast_to(np.asarray(obj, float), (n, 3)).copy()
    rb, rho = model.robot.body_radius, model.robot.turning_radius
    out = []
    for a in actions:
        pr = a.primitive
        sense = np.full(n, a.sense)
        param = np.full(n, 0.5 * (pr.d_range[0] + pr.d_range[1]) if pr.kind == "analytic" else 0.0)
        new = o + rotate(pr.nominal(param, sense), phi)
        if wall_slide and pr.motion in walls.THROWN:    # thrown into a wall, it slides along it (walls.py)
            new = walls.deflect(ws.half, model.object_radius, o, new)
        appr = pr.approach_pose(o, phi, sense)
        rest = pr.robot_end(new, phi, sense, param, obj=o)
        passed = {
            "object path": path_free(ws, pr, o[:, :2], new[:, :2], sense, model.object_radius, object_margin),
            "approach pose": ws.points_free(appr[:, :2], rb, robot_margin),
            "car path": ws.points_free(pr.motion_path(o, phi, sense, param, new), rb, robot_margin).all(axis=1),
            "rest pose": ws.points_free(rest[:, :2], rb, robot_margin),
            "chain sweep": sweep.chain_free(ws, pr, o, phi, sense),
        }
        if robot is not None:
            nav = dubins.shortest(np.broadcast_to(np.asarray(robot, float), (n, 3)), appr, rho)
            passed["u- Dubins path"] = sweep.clear_words(ws, nav, rb, robot_margin)[0]
        out.append(Applicability(a.label, phi, passed))
    return out


def car_fits(ws: Workspace, model: Model, action: Action, obj, phi: float, param: float, after, *,
             robot_margin: float = 0.10) -> bool:
    """True when one step's car poses and paths (approach pose, car path, rest pose) and the chain's
    sweep fit, as the tree builder checks them.

    Why: the adjustable planner re-aims a planned step from where the object really is; near a wall a
    few degrees move a strike's approach pose 1.7 m away by metres (paper_stuck_corner: 0.13 m beyond
    the top wall), so the re-aimed step is checked again before it is sent."""
    pr = action.primitive
    o = np.asarray(obj, float)[None]
    ph, s, pa = np.array([phi]), np.array([action.sense]), np.array([param])
    new = np.asarray(after, float)[None]
    rb = model.robot.body_radius
    appr = pr.approach_pose(o, ph, s)
    rest = pr.robot_end(new, ph, s, pa, obj=o)
    return bool(ws.points_free(appr[:, :2], rb, robot_margin)[0] and ws.points_free(rest[:, :2], rb, robot_margin)[0]
                and ws.points_free(pr.motion_path(o, ph, s, pa, new), rb, robot_margin).all()
                and (not ws.has_obstacles or sweep.chain_free(ws, pr, o, ph, s)[0]))


def explain(results: list[Applicability]) -> str:
    """One line per action, for an error message: which primitive failed which check."""
    return "; ".join(r.describe() for r in results)

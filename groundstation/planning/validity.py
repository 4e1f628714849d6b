"""Where a car may drive, and what a path costs: the state-validity checker of u- (the Dubins
approach) and the other drives the fleet compiles.

Why: OMPL keeps "is this state valid / how bad is this path" (its StateValidityChecker) apart from
the planners that ask it; here the compiler's approach, the MOCCT recipes (groundstation/mocct/recipes.py,
docking.py) and the calibration loop ask one `Clearance` which Dubins word keeps inside the fence and
off objects and obstacles, and whether a short straight move first makes room. Poses only; the
segments these paths become are written by groundstation/fleet/scripts.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from groundstation.geometry import TWO_PI, Point, Pose, wrap
from groundstation.planning import dubins


@dataclass(frozen=True)
class Clearance:
    """Where u- may drive: inside the arena (half sizes, minus `margin`) and clear of the discs `avoid`.

    Why: the shortest Dubins path often runs into a wall or over another object; the other five
    words are tried, shortest first, and the first one that keeps clear is used.
    """

    half_size: tuple[float, float] = (math.inf, math.inf)
    margin: float = 0.25
    avoid: tuple[tuple[float, float, float], ...] = ()     # (x, y, clearance radius)
    obstacles: tuple[tuple[Point, ...], ...] = ()           # static polygons (arena.obstacles), kept ...
    obstacle_margin: float = 0.2                            # ... this far from (car half length + slack)
    contact: float = 0.16       # m from a disc's centre where the car body touches it (object 7.5 cm + half a car)
    final_turn: int = 0         # +1 / -1: prefer words whose last arc turns left / right (0: any)
    final_turn_penalty: float = 3.0    # m of extra length a word with the wrong last turn counts as
    # ... and the intrusion it counts as: a right-turning word that brushes an avoid disc (not the car-body
    # contact zone, not the fence, both x100) beats a clear one that lays the chain on the wrong side,
    # which throws the strike into its other mode (20 cm lateral; calibration/README.md "Model A/B")
    final_turn_intrusion: float = 1.0

    def wrong_turn(self, types: np.ndarray, seg: np.ndarray, rho: float) -> bool:
        """True when the word's last arc (> 1 cm) turns against `final_turn`.

        Why: a chain dragged straight by one end straightens like a tractrix (its lateral offset
        decays as exp(-s / L)), so after a lead-in of about its length it still trails on the inside
        of the last turn; fixing that side makes a strike repeatable (calibration/README.md)."""
        if self.final_turn == 0:
            return False
        for k, ell in zip(types[::-1], seg[::-1], strict=True):
            if k != 0 and ell * rho > 0.01:
                return int(k) != self.final_turn
        return False

    def cost(self, pts: np.ndarray) -> float:
        """0 when every sampled point keeps clear; otherwise the summed depth of intrusion (fence x 100)."""
        hx, hy = self.half_size[0] - self.margin, self.half_size[1] - self.margin
        # leaving the fence stops the car (geofence failsafe), brushing an object only nudges it
        bad = 100.0 * (np.maximum(np.abs(pts[:, 0]) - hx, 0.0).sum() + np.maximum(np.abs(pts[:, 1]) - hy, 0.0).sum())
        for x, y, r in self.avoid:
            d = np.hypot(pts[:, 0] - x, pts[:, 1] - y)
            bad += np.maximum(r - d, 0.0).sum()
            # driving *into* it pushes the object along (metres, not a nudge): weigh it like a wall
            bad += 100.0 * np.maximum(min(self.contact, r) - d, 0.0).sum()
        for poly in self.obstacles:             # driving into a block stalls the car: weigh it like the fence
            d = polygon_distance(pts, poly)
            bad += 100.0 * np.maximum(self.obstacle_margin - d, 0.0).sum()
        return float(bad)


def polygon_distance(pts: np.ndarray, poly: tuple[Point, ...]) -> np.ndarray:
    """Signed distance of each point to a polygon's boundary (negative inside)."""
    pts = np.asarray(pts, float)[:, :2]
    v = np.asarray(poly, float)
    a, b = v, np.roll(v, -1, axis=0)
    ab = b - a
    t = np.clip(((pts[:, None, :] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    near = a[None] + t[..., None] * ab[None]
    dist = np.hypot(*(pts[:, None, :] - near).transpose(2, 0, 1)).min(1)
    # even-odd rule for inside
    x, y = pts[:, 0:1], pts[:, 1:2]
    cond = (a[None, :, 1] > y) != (b[None, :, 1] > y)
    xint = a[None, :, 0] + (y - a[None, :, 1]) * ab[None, :, 0] / np.where(ab[None, :, 1] == 0, 1e-12, ab[None, :, 1])
    inside = (cond & (x < xint)).sum(1) % 2 == 1
    return np.where(inside, -dist, dist)


def word_pieces(q0: Pose, types: np.ndarray, seg: np.ndarray, rho: float) -> list[dubins.Piece]:
    """The pieces (LINE/ARC with centres and sweeps) of Dubins word `types` with lengths `seg` (x rho) from q0."""
    x, y, h = q0
    out: list[dubins.Piece] = []
    for i in range(3):
        ell, k = float(seg[i]), int(types[i])
        nx, ny, nh = (float(v) for v in dubins.advance(np.array(x), np.array(y), np.array(h), np.array(k), ell, rho))
        if ell * rho > 1e-9:
            if k == 0:
                out.append(dubins.Piece("LINE", ell * rho, (x, y, h % TWO_PI), (nx, ny, nh % TWO_PI)))
            else:
                cx, cy = x - k * rho * math.sin(h), y + k * rho * math.cos(h)
                out.append(dubins.Piece("ARC", ell * rho, (x, y, h % TWO_PI), (nx, ny, nh % TWO_PI), (cx, cy),
                                        k * ell))
        x, y, h = nx, ny, nh
    return out


def approach_pieces(robot: Pose, start: Pose, rho: float, clear: Clearance | None = None) -> list[dubins.Piece]:
    """The u- path robot -> start: the shortest Dubins word, or (with `clear`) the shortest that keeps
    clear; none when the car is already there (dubins.pieces would give a full loop for q0 == q1)."""
    if math.dist(robot[:2], start[:2]) < 1e-3 and abs(wrap(robot[2] - start[2])) < 1e-3:
        return []
    return dubins.pieces(robot, start, rho) if clear is None else clear_pieces(robot, start, rho, clear)


def clear_pieces(robot: Pose, start: Pose, rho: float, clear: Clearance) -> list[dubins.Piece]:
    """The shortest Dubins word robot -> start that keeps clear (else the one intruding least)."""
    return clear_path(robot, start, rho, clear)[0]


def clear_path(robot: Pose, start: Pose, rho: float, clear: Clearance,
               exempt_own: bool = True) -> tuple[list[dubins.Piece], float, float]:
    """`clear_pieces` plus how deep the chosen path intrudes (0 = clear) and its length.

    Discs that already hold the car's start are ignored (it has to drive out of them anyway) unless
    `exempt_own` is False (comparing starts: one inside a disc must not look better for it)."""
    pieces, _, bad, total = choose_word(robot, start, rho, clear, exempt_own)
    return pieces, bad, total


def choose_word(robot: Pose, start: Pose, rho: float, clear: Clearance,
                 exempt_own: bool = True) -> tuple[list[dubins.Piece], float, float, float]:
    """(pieces, score, intrusion, length) of the best word: lowest score = intrusion plus
    `final_turn_intrusion` when its last arc turns the wrong way, then shortest ranked length."""
    own = tuple(d for d in clear.avoid if math.hypot(robot[0] - d[0], robot[1] - d[1]) < d[2])
    if own and exempt_own:
        clear = replace(clear, avoid=tuple(d for d in clear.avoid if d not in own))
    words = dubins.all_words(np.asarray(robot, float), np.asarray(start, float), rho)[:, 0, :]   # (6, 3)
    best: tuple[float, float, float, int, float] | None = None   # (score, ranked length, length, word, intrusion)
    for w in np.argsort(words.sum(axis=1)):
        if not np.all(np.isfinite(words[w])):
            continue
        total = float(words[w].sum()) * rho
        wrong = clear.wrong_turn(dubins.WORD_TYPES[w], words[w], rho)
        ranked = total + (clear.final_turn_penalty if wrong else 0.0)
        if best is not None and best[0] == 0.0 and ranked >= best[1]:
            continue
        paths = dubins.DubinsPaths(np.asarray(robot, float)[None], rho, np.array([w]), words[w][None],
                                   np.array([total]))
        pts = dubins.sample_poses(paths, max(8, int(total / 0.05)))[0]
        bad = clear.cost(pts)
        score = bad + (clear.final_turn_intrusion if wrong else 0.0)
        if best is None or (score, ranked) < best[:2]:
            best = (score, ranked, total, int(w), bad)
    assert best is not None
    return word_pieces(robot, dubins.WORD_TYPES[best[3]], words[best[3]], rho), best[0], best[4], best[2]


ROOM_MOVES = (-0.35, 0.35, -0.6, 0.6)      # m: straight moves tried before a u- that cannot keep clear



def room_move(robot: Pose, start: Pose, clear: Clearance, rho: float) -> float:
    """The short straight move (m, < 0 reverse; 0 none) to make first, when every Dubins word from here intrudes.

    Why: a car that stopped 0.4 m from the object facing it, with a block or wall beside it, has no
    word that keeps clear; the least-bad one can run straight through the object and push it metres
    (paper_obstacle with a non-uniform floor). Backing away first usually leaves room to turn. The move
    is taken only when it lowers the intrusion (the move's own points included)."""
    base = choose_word(robot, start, rho, clear)[1]
    if base == 0.0:
        return 0.0
    x, y, h = robot
    best: tuple[float, float, float] | None = None         # (intrusion, |move|, move)
    def nearest(px: float, py: float) -> float:
        return min((math.hypot(px - a[0], py - a[1]) for a in clear.avoid), default=math.inf)

    for d in ROOM_MOVES:
        nx, ny = x + d * math.cos(h), y + d * math.sin(h)
        if nearest(nx, ny) < nearest(x, y):
            continue                                        # making room means moving away from them
        line = np.column_stack([np.linspace(x, nx, 16), np.linspace(y, ny, 16)])
        bad = clear.cost(line[1:]) + choose_word((nx, ny, h), start, rho, clear, exempt_own=False)[1]
        if bad < base - 1e-6 and (best is None or (bad, abs(d)) < best[:2]):
            best = (bad, abs(d), d)
    return 0.0 if best is None else best[2]


def back_off_move(robot: Pose, clear: Clearance | None, dist: float = 0.35, cone: float = math.radians(70)) -> float:
    """The straight move (m, < 0 reverse; 0 none) away from an avoid disc the car starts inside of
    (in front: reverse; behind: forward).

    Why: after a strike the car can stop with the object just ahead of its bumper; every Dubins word
    then starts by pushing the object with the car body. The move is shortened (to no less than
    0.1 m, else none) where it would run the car into a wall or a block: a strike out of a corner
    ends with the wall behind the car, and backing into it stalls the car until the segment times
    out (paper_stuck_corner, docs/study.md "strike_showcase").
    """
    if clear is None:
        return 0.0
    x, y, h = robot
    for ax, ay, r in clear.avoid:
        d = math.hypot(ax - x, ay - y)
        if d >= r + 0.1:
            continue
        bearing = abs(wrap(math.atan2(ay - y, ax - x) - h))
        if bearing < cone or bearing > math.pi - cone:
            return _room_behind(robot, -dist if bearing < cone else dist, clear)
    return 0.0


BACK_OFF_ROOM = 0.15     # m a back-off keeps from the walls and blocks: the car's half diagonal (0.128) + 2 cm


def _room_behind(robot: Pose, move: float, clear: Clearance, least: float = 0.1) -> float:
    """`move` (m, signed), shortened in 5 cm steps until the straight line keeps BACK_OFF_ROOM from the
    walls and blocks (no deeper than the car already is); 0 when even `least` does not."""
    x, y, h = robot
    bare = replace(clear, avoid=(), margin=BACK_OFF_ROOM, obstacle_margin=BACK_OFF_ROOM)
    start = bare.cost(np.array([[x, y]]))
    d = move
    while abs(d) >= least - 1e-9:
        line = np.column_stack([x + np.linspace(0.0, d, 8) * math.cos(h), y + np.linspace(0.0, d, 8) * math.sin(h)])
        if bare.cost(line[1:]) <= 7 * start + 1e-9:
            return d
        d = math.copysign(abs(d) - 0.05, d)
    return 0.0

"""Particle RRT tree building (Kim 2017, Algorithms 2 and 3), numpy-vectorised.

Batched RRT: each round draws a batch of (X_rand, primitive, phi) samples, finds every sample's
nearest node with scipy cKDTrees rebuilt at most once per round, and only when their node set grew
(batches grow with the tree, so the rebuilds cost O(n log n) overall), runs NEW_STATE's collision checks on the whole batch at once,
and PROPAGATEs the weighted particle sets of the accepted children.

NEAREST(X_rand, U(phi)) returns the node whose *successor* under U(phi) lands closest to X_rand,
i.e. the nearest node to X_rand minus U's mean displacement; distances in (x, y, theta) use the
embedding (x, y, w cos theta, w sin theta) so heading wraps around.

Node costs (summed along a path by the search, eq 3.3):
  time   J1: robot navigation of u- (Dubins from the previous rest pose) + u + u+, in seconds;
  acc    J2: 1 - Pr(the transition lands within the reliability tolerance of its prediction X^),
             i.e. the primitive's own unreliability; accumulated error enters the goal term instead;
  risk   J3: probability mass of particles whose transition collides: the object's path, or the car's
             and a strike tail's swept paths moved with the particle (they are dropped).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from groundstation.planning import dubins, sweep, walls
from groundstation.planning.geometry import Workspace
from groundstation.planning.models import Model, Primitive, rotate, strike_phi

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Action:
    """A primitive with a rotation sense (-1 cw, +1 ccw): what SAMPLE() draws besides X_rand and phi."""

    primitive: Primitive
    sense: int

    @property
    def label(self) -> str:
        return self.primitive.name if self.sense == self.primitive.measured_sense else \
            f"{self.primitive.name}{'+' if self.sense > 0 else '-'}"


@dataclass(frozen=True)
class TreeConfig:
    """Tree-building knobs; defaults follow §3.4-3.5 (equal primitive proportions, 50 particles)."""

    nodes: int = 20000
    particles: int = 50
    adjustable: bool = True
    goal_bias: float = 0.15              # share of X_rand drawn near the goal (with steering: straight runs to it)
    coherence: float = 0.5              # share of NEAREST queries restricted to nodes reached by the same U
    theta_weight: float = 0.15          # metres per radian in the nearest-neighbour metric
    reliability_radius: float = 0.05    # J2 transition tolerance (the tracker's +-5 cm, §3.5.1)
    reliability_heading: float = 0.5    # rad
    path_samples: int = 10              # poses per Dubins path checked for collisions
    batch_min: int = 16
    batch_frac: float = 0.25
    batch_max: int = 25000
    max_rounds: int = 100000
    max_stale_rounds: int = 300         # consecutive rounds that add no node: give up growing
    check_robot: bool = True
    # NEW_STATE refuses a transition only where its *nominal* paths collide; how close the particles
    # come is J3's business (risk), so these extra clearances default to none
    obstacle_margin: float = 0.0        # m: nominal object transitions keep this clear of obstacles
    robot_margin: float = 0.0           # m: and the car's paths
    # a passage narrower than the car plus this on each side (between two blocks, or a block and the
    # fence) is never part of the car's path, while the object's may go through (Kim 2017 §3.7.3: the
    # object is struck through a gap the car cannot pass; Workspace.points_free's `gap`)
    gap_margin: float = 0.10
    # J3 may count a particle's car path as colliding when it passes within this of a block: the model
    # has no robot uncertainty (Design Decision 2) but a 1.5 m/s strike circle is not exact (HIL
    # fig3_15 Path-1, trial 2, with none: the car pinned on the block's corner, 4 strikes timed out).
    # Off by default: 0.10 makes every drag's wrap near the block risky, and Figure 3.15's Path-3
    # turns strike-led (paper.json, 30k nodes, seeds 1-3: median U1 share 0.1) -- to be tuned
    robot_risk_margin: float = 0.0
    # a strike thrown into an arena wall slides along it (walls.py, §3.7.3) instead of counting as a
    # collision. Off by default: its one constant is fitted on 5 strikes of one HIL corner run, and with it
    # the Figure 3.9 / 3.15 regimes move (tests/planning/test_preference_regimes.py); the wall and corner
    # showcase scenarios turn it on (planner.wall_slide), where no other primitive can leave the wall.
    wall_slide: bool = False
    tail_radius: float = 0.02           # m: the chain's half width, for the strike's tail sweep
    steer: float = 0.5                  # share of samples whose phi aims the primitive at X_rand (and U0's d)
    dtype: type = np.float32


class Tree:
    """Arrays of a particle RRT (preallocated to `nodes`); node 0 is the start."""

    def __init__(self, capacity: int, particles: int, dtype=np.float32):
        n, p = capacity, particles
        self.n = 0
        self.state = np.zeros((n, 3))
        self.parent = np.full(n, -1, np.int32)
        self.action = np.full(n, -1, np.int16)
        self.phi = np.zeros(n)
        self.param = np.zeros(n)
        self.depth = np.zeros(n, np.int32)
        self.family = np.full(n, -1, np.int16)     # action index if every edge from the root uses it
        self.robot_start = np.zeros((n, 3))
        self.robot_end = np.zeros((n, 3))
        self.approach = np.zeros((n, 3))
        self.time = np.zeros(n)
        self.acc = np.zeros(n)
        self.risk = np.zeros(n)
        self.particles = np.zeros((n, p, 3), dtype)
        self.weights = np.zeros((n, p), dtype)
        self.actions: tuple[Action, ...] = ()
        self.build_time_s = 0.0
        self.built = 0                  # nodes the RRT grew (the path simplifier appends more)
        self.samples_drawn = 0

    COLUMNS = ("state", "parent", "action", "phi", "param", "depth", "family", "robot_start", "robot_end",
               "approach", "time", "acc", "risk", "particles", "weights")

    def add(self, k: int, **cols: np.ndarray) -> np.ndarray:
        """Append k nodes (slice stores: the rows are contiguous); their indices. Grows the arrays when
        full (the path simplifier adds nodes after the tree was built)."""
        if self.n + k > self.state.shape[0]:
            extra = max(k, self.state.shape[0] // 8, 64)
            for key in self.COLUMNS:
                a = getattr(self, key)
                fill = -1 if key in ("parent", "action", "family") else 0
                setattr(self, key, np.concatenate([a, np.full((extra,) + a.shape[1:], fill, a.dtype)]))
        rows = slice(self.n, self.n + k)
        for key, val in cols.items():
            getattr(self, key)[rows] = val
        self.n += k
        return np.arange(rows.start, rows.stop)

    def children_order(self) -> list[np.ndarray]:
        """Node indices grouped by depth (parents always in an earlier group)."""
        d = self.depth[: self.n]
        order = np.argsort(d, kind="stable")
        bounds = np.searchsorted(d[order], np.arange(d.max() + 2))
        return [order[bounds[i]:bounds[i + 1]] for i in range(d.max() + 1)]


def embed(states: np.ndarray, w: float) -> np.ndarray:
    return np.column_stack([states[:, 0], states[:, 1], w * np.cos(states[:, 2]), w * np.sin(states[:, 2])])


def _kd(points: np.ndarray) -> cKDTree:
    """A KD-tree that is cheap to build (it is rebuilt every round): sliding-midpoint, no compaction."""
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def _query(kd: cKDTree, q: np.ndarray) -> np.ndarray:
    """Nearest indices in one thread: the batches are small, and threads on a busy 2-core
    machine cost more CPU than they save (results do not depend on the thread count)."""
    return kd.query(q, workers=1)[1]


class _Nearest:
    """NEAREST's index over a growing tree: node embeddings computed once per node, and KD-trees rebuilt
    only when their node set grew (a family's subtree often gains nothing in a round).

    Why a class: the tree only ever appends nodes and never changes a node's state or family, so an
    embedding row or a KD-tree over the same node set is the same as one recomputed from scratch.
    """

    def __init__(self, tree: Tree, w: float):
        self.tree = tree
        self.w = w
        self.emb = np.empty((tree.state.shape[0], 4))
        self.done = 0                                   # nodes embedded so far
        self._all: tuple[int, cKDTree] | None = None    # (node count, KD-tree over all nodes)
        self._fam: dict[int, tuple[int, np.ndarray, cKDTree]] = {}   # action -> (members, rows, KD-tree)

    def _sync(self) -> int:
        n = self.tree.n
        if self.done < n:
            self.emb[self.done:n] = embed(self.tree.state[self.done:n], self.w)
            self.done = n
        return n

    def _all_kd(self, n: int) -> cKDTree:
        if self._all is None or self._all[0] != n:
            self._all = (n, _kd(self.emb[:n]))
        return self._all[1]

    def _family_kd(self, a: int, n: int) -> tuple[np.ndarray, cKDTree]:
        """The root and the nodes reached by action `a` alone, and their KD-tree."""
        members = np.flatnonzero(self.tree.family[:n] == a)
        hit = self._fam.get(a)
        if hit is None or hit[0] != members.size:       # append-only: same count, same node set
            rows = np.concatenate([[0], members])
            hit = (members.size, rows, _kd(self.emb[rows]))
            self._fam[a] = hit
        return hit[1], hit[2]

    def __call__(self, query: np.ndarray, act: np.ndarray, coherent: np.ndarray, n_act: int) -> np.ndarray:
        """NEAREST(X_rand, U(phi), tree): nearest node overall, or (for `coherent` samples) among the root
        and the nodes reached by that primitive alone, so the tree also holds single-primitive subtrees
        (the U0-only / U1-only / U2-only paths of Figure 3.9) next to the mixed ones."""
        n = self._sync()
        q = embed(query, self.w)
        near = np.empty(q.shape[0], np.int64)
        free = ~coherent             # a coherent sample's answer comes from its family's tree only
        if free.any():
            near[free] = _query(self._all_kd(n), q[free])
        for a in range(n_act):
            sel = coherent & (act == a)
            if not sel.any():
                continue
            rows, kd = self._family_kd(a, n)
            near[sel] = rows[_query(kd, q[sel])]
        return near


def path_free(ws: Workspace, prim: Primitive, before: np.ndarray, after: np.ndarray, sense: np.ndarray,
              radius: float, extra: float) -> np.ndarray:
    """The object's disc clears obstacles along `prim.transition_path` (each leg keeps the clearance
    the disc had where the move starts: an object against a block may leave it)."""
    pts = prim.transition_path(before, after, sense)
    m, e = ws.departure_margins(before, radius, extra)
    ok = np.ones(before.shape[:-1], bool)
    for p, q in zip(pts[:-1], pts[1:], strict=True):
        ok &= ws.segments_free(p, q, m, e)
    return ok


def make_actions(model: Model, names: tuple[str, ...], senses: tuple[int, ...] | None = None) -> tuple[Action, ...]:
    """Actions for primitive names; each in its measured sense unless `senses` lists both."""
    out = []
    for name in names:
        prim = model.primitive(name)
        for s in (senses or (prim.measured_sense,)):
            out.append(Action(prim, s))
    return tuple(out)


@dataclass
class _Batch:
    """One round's samples after SAMPLE and NEAREST: per sample its action, phi, parameter, parent, new state."""

    act: np.ndarray
    phi: np.ndarray
    param: np.ndarray
    sense: np.ndarray
    near: np.ndarray
    new: np.ndarray
    aim: np.ndarray | None = None       # thrown into a wall: the undeflected nominal end (walls.deflect)

    def of(self, actions: tuple[Action, ...]):
        """(action index, action, boolean selector) for each action drawn at least once."""
        for a_i, a in enumerate(actions):
            sel = self.act == a_i
            if sel.any():
                yield a_i, a, sel


@dataclass
class _Legs:
    """The robot's side of each sample: u- approach and start, u's end, u+'s rest pose, times and Dubins legs."""

    appr: np.ndarray
    rstart: np.ndarray
    rend: np.ndarray
    mend: np.ndarray
    dur: np.ndarray
    extra: np.ndarray
    free_term: np.ndarray
    nav: dubins.DubinsPaths
    term: dubins.DubinsPaths | None
    term_len: np.ndarray


def build_tree(start: np.ndarray, robot_pose: np.ndarray, ws: Workspace, model: Model,
               actions: tuple[Action, ...], cfg: TreeConfig, rng: np.random.Generator,
               goal: np.ndarray | None = None, goal_heading: bool = True) -> Tree:
    """Algorithm 2: grow the tree from the object's start state and the robot's start pose.

    Why batched: one round of SAMPLE / NEAREST / NEW_STATE / PROPAGATE over many samples at once keeps
    the work in numpy; the random draws happen in the same order as in the one-at-a-time algorithm's loop.
    """
    t0 = _time.perf_counter()
    P = cfg.particles
    tree = Tree(cfg.nodes, P, cfg.dtype)
    tree.actions = actions
    start = np.asarray(start, float)
    tree.add(1, state=start[None], robot_end=np.asarray(robot_pose, float)[None],
             robot_start=np.asarray(robot_pose, float)[None], approach=np.asarray(robot_pose, float)[None],
             particles=np.broadcast_to(start.astype(cfg.dtype), (1, P, 3)),
             weights=np.full((1, P), 1.0 / P, cfg.dtype))
    half = np.array(ws.half) - model.object_radius
    rounds = stale = 0
    nearest = _Nearest(tree, cfg.theta_weight)
    while tree.n < cfg.nodes and rounds < cfg.max_rounds:
        rounds += 1
        want = int(min(max(cfg.batch_min, tree.n * cfg.batch_frac), cfg.batch_max, cfg.nodes - tree.n))
        b = _sample(tree, nearest, actions, cfg, rng, half, goal, goal_heading, int(want * 1.25) + 4)
        if cfg.wall_slide:
            _deflect_thrown(b, tree, ws, model, actions)
        legs = _robot_legs(tree, actions, b, model.robot.turning_radius)
        ok, sw = _new_state_free(tree, ws, model, actions, cfg, b, legs)
        idx = np.flatnonzero(ok)[:want]
        if idx.size == 0:
            stale += 1
            if stale >= cfg.max_stale_rounds:
                break           # nothing can grow (e.g. the object is pressed against a wall): no hang
            continue
        stale = 0
        _propagate(tree, ws, model, actions, cfg, rng, b, legs, idx, None if sw is None else sw.take(idx))
    tree.build_time_s = _time.perf_counter() - t0
    tree.built = tree.n
    return tree


def extend(tree: Tree, ws: Workspace, model: Model, cfg: TreeConfig, rng: np.random.Generator,
           parents: np.ndarray, act: np.ndarray, param: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Add one child per row: action `act` from node `parents` with phi aimed so the mean displacement
    lands on `targets` (x, y); NEW_STATE and PROPAGATE as in the tree. Node ids, -1 where refused.

    Why: the path simplifier re-propagates the particles of a shortened path through the same
    checks and costs as the tree's own nodes."""
    m = parents.shape[0]
    out = np.full(m, -1, np.int64)
    if m == 0:
        return out
    actions = tree.actions
    phi = np.zeros(m)
    sense = np.zeros(m)
    disp = np.zeros((m, 3))
    for a_i, a in enumerate(actions):
        sel = act == a_i
        if sel.any():
            disp[sel] = a.primitive.nominal(param[sel], a.sense)
            sense[sel] = a.sense
    gap = targets[:, :2] - tree.state[parents, :2]
    phi = np.mod(np.arctan2(gap[:, 1], gap[:, 0]) - np.arctan2(disp[:, 1], disp[:, 0]), TWO_PI)
    new = tree.state[parents] + rotate(disp, phi)
    new[:, 2] = np.mod(new[:, 2], TWO_PI)
    b = _Batch(act.astype(np.int64), phi, param.astype(float), sense, parents.astype(np.int64), new)
    legs = _robot_legs(tree, actions, b, model.robot.turning_radius)
    ok, sw = _new_state_free(tree, ws, model, actions, cfg, b, legs)
    idx = np.flatnonzero(ok)
    if idx.size:
        n0 = tree.n
        _propagate(tree, ws, model, actions, cfg, rng, b, legs, idx, None if sw is None else sw.take(idx))
        out[idx] = n0 + np.arange(idx.size)
    return out


def _sample(tree: Tree, nearest: _Nearest, actions: tuple[Action, ...], cfg: TreeConfig,
            rng: np.random.Generator, half: np.ndarray, goal: np.ndarray | None, goal_heading: bool, m: int) -> _Batch:
    """SAMPLE (X_rand uniform over the free box, a primitive in equal proportions, phi in [0, 2pi)) and
    NEAREST: the node whose successor under U(phi) is closest to X_rand."""
    tree.samples_drawn += m
    x_rand = np.column_stack([rng.uniform(-half[0], half[0], m), rng.uniform(-half[1], half[1], m),
                              rng.uniform(0, TWO_PI, m)])
    if goal is not None and cfg.goal_bias > 0:
        g = rng.random(m) < cfg.goal_bias
        x_rand[g, :2] = goal[:2] + rng.normal(0, 0.1, (g.sum(), 2))
        if goal_heading:
            x_rand[g, 2] = goal[2] + rng.normal(0, 0.2, g.sum())
    act = rng.integers(0, len(actions), m)
    phi = rng.uniform(0, TWO_PI, m)
    param = np.zeros(m)
    disp = np.zeros((m, 3))
    sense = np.zeros(m)
    for a_i, a in enumerate(actions):
        sel = act == a_i
        k = int(sel.sum())
        if not k:
            continue
        param[sel] = a.primitive.sample_param(rng, k)
        disp[sel] = a.primitive.nominal(param[sel], a.sense)
        sense[sel] = a.sense
    dworld = rotate(disp, phi)
    coherent = rng.random(m) < cfg.coherence
    steered = rng.random(m) < cfg.steer
    steer = np.flatnonzero(steered)
    near = np.zeros(m, np.int64)
    free = np.flatnonzero(~steered)
    if free.size:
        near[free] = nearest(x_rand[free] - dworld[free], act[free], coherent[free], len(actions))
    if steer.size:
        # steered samples (RRT's STEER): the nearest node to X_rand, phi aimed so the primitive's mean
        # displacement points at X_rand, U0's d matched to the distance; straight runs towards the goal
        # come from these, where a random phi rarely points anywhere useful
        near[steer] = nearest(x_rand[steer], act[steer], coherent[steer], len(actions))
        gap = x_rand[steer, :2] - tree.state[near[steer], :2]
        dist = np.hypot(gap[:, 0], gap[:, 1])
        for a_i, a in enumerate(actions):
            rows = np.flatnonzero(act[steer] == a_i)
            if not rows.size:
                continue
            pr, st = a.primitive, steer[rows]
            if pr.kind == "analytic":
                unit = np.hypot(*pr.nominal(np.ones(1), a.sense)[0, :2])     # object travel per m of d
                param[st] = np.clip(dist[rows] / max(unit, 1e-9), *pr.d_range)
                disp[st] = pr.nominal(param[st], a.sense)
            phi[st] = np.mod(np.arctan2(gap[rows, 1], gap[rows, 0]) - np.arctan2(disp[st, 1], disp[st, 0]), TWO_PI)
        dworld[steer] = rotate(disp[steer], phi[steer])
    new = tree.state[near] + dworld
    new[:, 2] = np.mod(new[:, 2], TWO_PI)
    return _Batch(act, phi, param, sense, near, new)


def _deflect_thrown(b: _Batch, tree: Tree, ws: Workspace, model: Model, actions: tuple[Action, ...]) -> None:
    """A strike thrown into an arena wall slides along it (walls.py): its new state is where it stops, its
    aim the undeflected end (the adjustable re-aiming and the particles use that)."""
    thrown = np.array([a.primitive.motion in walls.THROWN for a in actions])[b.act]
    if thrown.any():
        b.aim = b.new.copy()
        b.new[thrown] = walls.deflect(ws.half, model.object_radius, tree.state[b.near[thrown]], b.new[thrown])


def _robot_legs(tree: Tree, actions: tuple[Action, ...], b: _Batch, rho: float) -> _Legs:
    """Each sample's robot poses (approach, start, end of u, rest) and its Dubins u- (and free u+)."""
    m = b.act.shape[0]
    appr, rstart, rend, mend = (np.zeros((m, 3)) for _ in range(4))
    dur = np.zeros(m)
    extra = np.zeros(m)
    free_term = np.zeros(m, bool)
    for _, a, sel in b.of(actions):
        pr = a.primitive
        o, ph, s, pa, nw = tree.state[b.near[sel]], b.phi[sel], b.sense[sel], b.param[sel], b.new[sel]
        appr[sel] = pr.approach_pose(o, ph, s)
        rstart[sel] = pr.start_pose(o, ph, s)
        rend[sel] = pr.robot_end(nw, ph, s, pa, obj=o)
        mend[sel] = pr.motion_end_pose(o, ph, s, pa, nw)
        dur[sel] = pr.duration(pa)
        extra[sel] = pr.extra_init_length()
        free_term[sel] = pr.has_free_termination()
    nav = dubins.shortest(tree.robot_end[b.near], appr, rho)
    term_len = np.zeros(m)
    term = None
    if free_term.any():
        term = dubins.shortest(mend[free_term], rend[free_term], rho)
        term_len[free_term] = term.length
    return _Legs(appr, rstart, rend, mend, dur, extra, free_term, nav, term, term_len)


def _new_state_free(tree: Tree, ws: Workspace, model: Model, actions: tuple[Action, ...], cfg: TreeConfig,
                    b: _Batch, legs: _Legs) -> tuple[np.ndarray, _Swept | None]:
    """NEW_STATE: the nominal object transition and (with `check_robot`) the car's poses and paths and
    the strike's tail sweep are free; also the swept points of the rows checked, for J3."""
    ok = np.zeros(b.act.shape[0], bool)
    for _, a, sel in b.of(actions):
        sel = np.flatnonzero(sel)
        ok[sel] = path_free(ws, a.primitive, tree.state[b.near[sel], :2], b.new[sel, :2], b.sense[sel],
                            model.object_radius, cfg.obstacle_margin)
    if not cfg.check_robot:
        return ok, None
    r_bot, rm, rho = model.robot.body_radius, cfg.robot_margin, model.robot.turning_radius
    # the approach and rest poses first (cheap, and a strike's approach often lies past the fence)
    gm = cfg.gap_margin
    ok &= ws.points_free(legs.appr[:, :2], r_bot, rm, gap=gm) & ws.points_free(legs.rend[:, :2], r_bot, rm, gap=gm)
    if ws.has_obstacles:                # the chain must reach the object through free space (sweep.py)
        for a_i, a in enumerate(actions):
            sel = np.flatnonzero(ok & (b.act == a_i))
            if sel.size:
                ok[sel] &= sweep.chain_free(ws, a.primitive, tree.state[b.near[sel]], b.phi[sel], b.sense[sel])
    nav = legs.nav
    idx = np.flatnonzero(ok)
    if idx.size:
        sub = dubins.DubinsPaths(nav.q0[idx], rho, nav.word[idx], nav.seg[idx], nav.length[idx])
        # every 0.1 m (no gap jumped); a colliding shortest word gives way to the shortest clear one
        free, sub = sweep.clear_words(ws, sub, r_bot, rm, cfg.path_samples, gap=gm)
        ok[idx] &= free
        nav.word[idx], nav.seg[idx], nav.length[idx] = sub.word, sub.seg, sub.length
    idx = np.flatnonzero(ok & legs.free_term)
    if idx.size:
        term = legs.term
        assert term is not None
        t_idx = np.searchsorted(np.flatnonzero(legs.free_term), idx)
        sub = dubins.DubinsPaths(term.q0[t_idx], rho, term.word[t_idx], term.seg[t_idx], term.length[t_idx])
        ok[idx] &= sweep.dubins_free(ws, sub, r_bot, 0.0, cfg.path_samples, gap=gm)
    # the swept points (also what the particles' risk is judged on): the motion, and a strike's tail
    rows = np.flatnonzero(ok)
    sw = _swept(tree, actions, cfg, b, legs, rows, rho)
    free = ws.points_free(sw.robot, r_bot, rm, gap=gm).all(axis=1)
    # with wall slides on, a chain whipped along an arena wall is the manoeuvre (Figure 3.23), not a hit
    free &= ws.points_free(sw.tail, cfg.tail_radius, walls=not cfg.wall_slide).all(axis=1) | ~sw.has_tail
    ok[rows] = free
    return ok, sw


@dataclass
class _Swept:
    """Where the car (and a strike's tail) pass during one sample's u-, u, u+: points in the world frame."""

    rows: np.ndarray            # sample rows these belong to
    robot: np.ndarray           # (k, K, 2) car body centres
    tail: np.ndarray            # (k, T, 2) the tail's sweep (strikes), else copies of the object
    has_tail: np.ndarray        # (k,)

    def take(self, rows: np.ndarray) -> _Swept:
        i = np.searchsorted(self.rows, rows)
        return _Swept(rows, self.robot[i], self.tail[i], self.has_tail[i])


def _swept(tree: Tree, actions: tuple[Action, ...], cfg: TreeConfig, b: _Batch, legs: _Legs,
           rows: np.ndarray, rho: float, tail_k: int = 12) -> _Swept:
    """The car's approach and rest poses, its u-/u motion (lead-in, wrap or strike circle, drag line),
    its Dubins u- (and a free u+), and for strikes the circle of `strike_reach` the stiffened tail sweeps."""
    k = rows.size
    ns = cfg.path_samples
    motion_pts = 36                       # Primitive.motion_path's default 3 x 12 points
    robot = np.empty((k, 2 + motion_pts + 2 * ns, 2))
    tail = np.empty((k, tail_k, 2))
    has_tail = np.zeros(k, bool)
    robot[:, 0] = legs.appr[rows, :2]
    robot[:, 1] = legs.rend[rows, :2]
    ang = np.linspace(0.0, TWO_PI, tail_k, endpoint=False)
    for a_i, a in enumerate(actions):
        sel = np.flatnonzero(b.act[rows] == a_i)
        if not sel.size:
            continue
        r = rows[sel]
        pr = a.primitive
        obj = tree.state[b.near[r]]
        robot[sel, 2:2 + motion_pts] = pr.motion_path(obj, b.phi[r], b.sense[r], b.param[r], b.new[r],
                                                      poses=(legs.appr[r], legs.rstart[r], legs.mend[r]))
        tail[sel] = obj[:, None, :2]
        if pr.motion in ("strike", "hook_strike"):
            g = pr.geometry
            ph = strike_phi(g, b.phi[r], b.sense[r]) if pr.motion == "strike" else b.phi[r]   # aimed layout
            c, sn = np.cos(ph), np.sin(ph)
            cx = obj[:, 0] - sn * b.sense[r] * g["strike_reach"]
            cy = obj[:, 1] + c * b.sense[r] * g["strike_reach"]
            tail[sel, :, 0] = cx[:, None] + g["strike_reach"] * np.cos(ang)[None]
            tail[sel, :, 1] = cy[:, None] + g["strike_reach"] * np.sin(ang)[None]
            has_tail[sel] = True
    nav = legs.nav
    sub = dubins.DubinsPaths(nav.q0[rows], rho, nav.word[rows], nav.seg[rows], nav.length[rows])
    robot[:, 2 + motion_pts:2 + motion_pts + ns] = dubins.sample_poses(sub, ns)[..., :2]
    robot[:, 2 + motion_pts + ns:] = legs.rend[rows, None, :2]
    ft = np.flatnonzero(legs.free_term[rows])
    if ft.size:
        term = legs.term
        assert term is not None
        t_idx = np.searchsorted(np.flatnonzero(legs.free_term), rows[ft])
        sub = dubins.DubinsPaths(term.q0[t_idx], rho, term.word[t_idx], term.seg[t_idx], term.length[t_idx])
        robot[ft, 2 + motion_pts + ns:] = dubins.sample_poses(sub, ns)[..., :2]
    return _Swept(rows, robot, tail, has_tail)


def _swept_free(ws: Workspace, pts: np.ndarray, shift: np.ndarray, radius: float, extra: float = 0.0,
                walls: bool = True) -> np.ndarray:
    """(k, P): the points (k, K, 2) shifted by each particle's offset (k, P, 2) keep a disc of `radius` clear
    of the fence and `radius + extra` clear of obstacles.

    Why this way: the robot's motion follows the object (Design Decision 2), so a particle's car path
    is the nominal one moved by the particle's offset. A moved path leaves the arena iff one of its
    extreme points does (four comparisons per particle); a point farther from every block's bounding
    box than the largest offset cannot hit a block, so only the few points that pass close to one are
    checked particle by particle."""
    k, P = shift.shape[:2]
    if k == 0:
        return np.ones((k, P), bool)
    # the fence, exactly: a shifted point crosses a wall iff the path's extreme point does
    hx, hy = ws.half[0] - radius, ws.half[1] - radius
    sx, sy = shift[..., 0], shift[..., 1]
    bad = (pts[..., 0].max(axis=1)[:, None] + sx > hx) | (pts[..., 0].min(axis=1)[:, None] + sx < -hx) | \
          (pts[..., 1].max(axis=1)[:, None] + sy > hy) | (pts[..., 1].min(axis=1)[:, None] + sy < -hy)
    if not walls:                       # (a chain whipped along an arena wall: only blocks count)
        bad[:] = False
    if ws.has_obstacles:
        room = ws.clearance_bound(pts, walls=False) - radius - extra    # (k, K), <= the distance to a block
        reach = np.hypot(sx, sy).max(axis=1)                            # (k,)
        ri, ki = np.nonzero(room <= reach[:, None])
        if ri.size:
            hit = ~ws.points_free(pts[ri, ki][:, None, :] + shift[ri], radius, extra)    # (pairs, P)
            np.logical_or.at(bad, ri, hit)
    return ~bad


def _propagate(tree: Tree, ws: Workspace, model: Model, actions: tuple[Action, ...], cfg: TreeConfig,
               rng: np.random.Generator, b: _Batch, legs: _Legs, idx: np.ndarray, sw: _Swept | None) -> None:
    """PROPAGATE (Algorithm 3): the accepted samples' particles (parent's + sampled displacements), their
    weights and reliability (J2), added to the tree as new nodes. J3 (risk) is the weight of the particles
    whose transition collides: the object's path, or the car's or the tail's swept path moved with the
    particle; those particles are dropped (UPDATE_WEIGHT) and the rest renormalised."""
    P = cfg.particles
    r_obj = model.object_radius
    par = b.near[idx]
    act = b.act[idx]
    param, sense, new = b.param[idx], b.sense[idx], b.new[idx]
    aim = new if b.aim is None else b.aim[idx]
    old = tree.particles[par].astype(np.float64)
    wold = tree.weights[par].astype(np.float64)
    newp = np.empty_like(old)
    close = np.empty(old.shape[:2], bool)
    groups = _groups(act, len(actions))
    for a_i, rows in groups:
        newp[rows], close[rows] = _transition(actions[a_i].primitive, actions[a_i].sense, cfg, rng, old[rows],
                                              param[rows], b.phi[idx[rows]], aim[rows])
        if cfg.wall_slide and actions[a_i].primitive.motion in walls.THROWN:
            newp[rows] = walls.deflect(ws.half, r_obj, old[rows], newp[rows])
    newp[..., 2] = np.mod(newp[..., 2], TWO_PI)
    if ws.has_obstacles:
        hit_free = np.ones(old.shape[:2], bool)
        for a_i, rows in groups:
            hit_free[rows] = path_free(ws, actions[a_i].primitive, old[rows, :, :2], newp[rows, :, :2],
                                       sense[rows][:, None], r_obj, 0.0)
    else:
        hit_free = ws.in_arena(newp[..., :2], np.minimum(r_obj, ws.clearance(old[..., :2]) - 1e-3))
    if sw is not None:
        shift = old[..., :2] - tree.state[par][:, None, :2]    # each particle's offset from the node
        hit_free &= _swept_free(ws, sw.robot, shift, model.robot.body_radius, cfg.robot_risk_margin)
        t = np.flatnonzero(sw.has_tail)
        if t.size:
            hit_free[t] &= _swept_free(ws, sw.tail[t], shift[t], cfg.tail_radius, walls=not cfg.wall_slide)
            if ws.has_obstacles and not cfg.wall_slide:
                # the chain sweeps its whole circle before the hit (the car turns 470-550° at speed first,
                # bench/strike_probe.py), so a block between two of its points is struck too: 12 points lie
                # 0.44 m apart on the 0.84 m circle and a 4 cm wall passes between them (paper_passage: the
                # one-strike plan's chain crosses the wall on every turn; in the HIL it then moved the object
                # 0-0.65 m, off line, instead of 0.77-0.97 m on line in the open). Counted in J3 (a rejection
                # leaves the passage no plan: no strike through its 0.30 m gap keeps its circle off the wall)
                cross = ~ws.segments_free(sw.tail[t], np.roll(sw.tail[t], -1, axis=1), cfg.tail_radius).all(axis=1)
                hit_free[t[cross]] = False
    w = wold * hit_free
    mass_old = wold.sum(axis=1)
    mass = w.sum(axis=1)
    risk = 1.0 - np.divide(mass, mass_old, out=np.zeros_like(mass), where=mass_old > 0)
    dead = mass <= 0
    w = np.where(dead[:, None], 1.0 / P, w / np.where(dead, 1.0, mass)[:, None])
    acc = 1.0 - (w * close).sum(axis=1)
    node_time = (legs.nav.length[idx] + legs.extra[idx] + legs.term_len[idx]) / model.robot.nav_speed + legs.dur[idx]
    tree.add(idx.size, state=new, parent=par, action=act, phi=np.mod(b.phi[idx], TWO_PI), param=param,
             depth=tree.depth[par] + 1, family=np.where((par == 0) | (tree.family[par] == act), act, -1),
             robot_start=legs.rstart[idx], robot_end=legs.rend[idx], approach=legs.appr[idx],
             time=node_time, acc=acc, risk=risk, particles=newp.astype(cfg.dtype), weights=w.astype(cfg.dtype))


def _groups(act: np.ndarray, n_act: int) -> list[tuple[int, np.ndarray]]:
    """(action index, row indices) for each action drawn at least once, in action order (the RNG order)."""
    out = []
    for a_i in range(n_act):
        rows = np.flatnonzero(act == a_i)
        if rows.size:
            out.append((a_i, rows))
    return out


def _transition(prim: Primitive, sense: int, cfg: TreeConfig, rng: np.random.Generator, old: np.ndarray,
                param: np.ndarray, phi: np.ndarray, new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One action's sampled particle transitions (k, P, 3), heading not yet wrapped, and which of them land
    within the reliability tolerance of the prediction (k, P)."""
    d = prim.sample(rng, param, cfg.particles, sense)
    mu = prim.nominal(param, sense)
    if cfg.adjustable:
        # the adjustable planner re-aims phi from each particle's own state (§3.5.2.1)
        tgt = new[:, None, :2] - old[..., :2]
        ph = np.arctan2(tgt[..., 1], tgt[..., 0]) - np.arctan2(mu[:, 1], mu[:, 0])[:, None]
    else:
        ph = np.broadcast_to(phi[:, None], d.shape[:2])
    moved = rotate(d, ph)
    moved += old
    # transition reliability: the sampled displacement lands within tolerance of the prediction
    e = d - mu[:, None, :]
    close = (np.hypot(e[..., 0], e[..., 1]) < cfg.reliability_radius) & (np.abs(e[..., 2]) < cfg.reliability_heading)
    return moved, close

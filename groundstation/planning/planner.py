"""Single-object planning front end: scenario in, `SinglePlan` out; `Planner.next_step` for execution.

Variants (§3.5.2.1):
  simple                 the plan's phi is used as planned (errors propagate; tree built that way);
  adjustable             phi is recomputed from the observed object state at each primitive start so
                         the primitive's mean displacement aims at the planned next state;
  adjustable+replanning  as adjustable, and when the observed state is further than the threshold
                         from the planned one, a new path is searched from the observed state: first in
                         the existing tree (the subtree of the nearest node, if it is close enough),
                         else in a fresh tree rooted at the observed state.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field, replace

import numpy as np

from groundstation.errors import BadInput
from groundstation.geometry import Pose
from groundstation.planning import applicability, dubins, sweep, walls
from groundstation.planning.geometry import Workspace
from groundstation.planning.models import Model, load_model
from groundstation.planning.motion import MotionSegment, RobotMotion, describe, navigation
from groundstation.planning.rrt import Action, Tree, TreeConfig, build_tree, embed, make_actions, path_free
from groundstation.planning.search import (
    SAFETY_SCALE,
    TIME_SCALE,
    GoalRegion,
    SearchResult,
    Weights,
    search,
    subtree_mask,
)
from groundstation.planning.simplify import simplify as simplify_path
from groundstation.scenario import VARIANTS, Scenario

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class PlanStep:
    """One primitive of a plan, with the robot geometry the executor needs."""

    name: str                       # primitive name (U0, U1, U2, HOOK_TOW, ...)
    phi: float                      # push direction in the arena frame (rad)
    rotation: str                   # "cw" | "ccw": the object's rotation sense
    param: float                    # U0: object travel d (m); 0 otherwise
    object_before: Pose
    object_after: Pose              # predicted (model mean)
    robot_approach_pose: Pose       # end of the u- Dubins path
    robot_start_pose: Pose          # where the object-moving motion starts (end of u-)
    robot_end_pose: Pose            # predicted rest pose after u+
    duration: float                 # predicted seconds, navigation included
    navigation: tuple[MotionSegment, ...]   # u- Dubins path from the previous robot pose
    motion: RobotMotion             # u- tail, u and u+ segments
    cost_time: float = 0.0          # J1 share (s)
    cost_accuracy: float = 0.0      # J2 share
    cost_safety: float = 0.0        # J3 share
    spread: tuple[float, float, float] = (0.0, 0.0, 0.0)   # particle std (m, m, rad) after the step
    navigation_length: float = 0.0  # metres of the u- Dubins path

    def to_json(self) -> dict:
        return {
            "name": self.name, "phi": self.phi, "rotation": self.rotation, "param": self.param,
            "object_before": list(self.object_before), "object_after": list(self.object_after),
            "robot_approach_pose": list(self.robot_approach_pose), "robot_start_pose": list(self.robot_start_pose),
            "robot_end_pose": list(self.robot_end_pose), "duration": self.duration,
            "costs": {"time": self.cost_time, "accuracy": self.cost_accuracy, "safety": self.cost_safety},
            "risk": self.cost_safety,       # predicted probability that this transition collides (J3 share)
            "spread": list(self.spread), "navigation_length": self.navigation_length,
            "navigation": [_seg_json(s) for s in self.navigation],
            "segments": [_seg_json(s) for s in self.motion.segments],
            "geometry": dict(self.motion.geometry),
        }


def _seg_json(s: MotionSegment) -> dict:
    """The wire fields of a planned segment (kind and end by name) and its phase."""
    g = s.segment
    return {"kind": s.kind, "speed": g.speed, "end": s.end, "timeout": g.timeout, "arg": g.arg, "x": g.x, "y": g.y,
            "z": g.z, "phase": s.phase}


@dataclass(frozen=True)
class PlanCosts:
    time: float          # J1, seconds
    accuracy: float      # J2
    safety: float        # J3 (predicted collision probability, summed over transitions)
    total: float         # alpha-weighted (J1 in 1/60 s, J3 x 14: search.TIME_SCALE, SAFETY_SCALE)
    goal_probability: float


@dataclass(frozen=True)
class SinglePlan:
    steps: tuple[PlanStep, ...]
    predicted_final: Pose
    costs: PlanCosts
    tree_nodes: int
    planning_time_s: float
    variant: str
    seed: int
    weights: Weights
    start: Pose
    goal: GoalRegion
    robot_start: Pose

    def to_json(self) -> dict:
        return {
            "primitives": [s.to_json() for s in self.steps],
            "predicted_final": list(self.predicted_final),
            "costs": {"time": self.costs.time, "accuracy": self.costs.accuracy, "safety": self.costs.safety,
                      "total": self.costs.total, "goal_probability": self.costs.goal_probability,
                      "units": {"time": "s", "safety": "summed predicted collision probability",
                                "total": f"alpha_time*{TIME_SCALE:g}*J1[s] + alpha_accuracy*J2 + "
                                         f"alpha_safety*{SAFETY_SCALE:g}*J3"}},
            "tree_nodes": self.tree_nodes,
            "planning_time_s": self.planning_time_s,
            "variant": self.variant,
            "seed": self.seed,
            "preferences": {"time": self.weights.time, "accuracy": self.weights.accuracy,
                            "safety": self.weights.safety},
        }


@dataclass
class _Setup:
    model: Model
    ws: Workspace
    actions: tuple[Action, ...]
    cfg: TreeConfig
    goal: GoalRegion
    weights: Weights
    start: np.ndarray
    robot: np.ndarray
    variant: str
    seed: int
    replan_threshold: float
    extra: dict = field(default_factory=dict)


def _finite(name: str, v) -> None:
    if not np.all(np.isfinite(np.asarray(v, float))):
        raise BadInput(f"{name} must be finite numbers, got {v}; fix the scenario")


def _setup(scenario: Scenario, *, seed: int | None, nodes: int | None, particles: int | None, variant: str | None,
           weights: Weights | None, model: Model | str | None, heading_tolerance: float, robot_id: str | None,
           senses: tuple[int, ...] | None, primitives: tuple[str, ...] | None) -> _Setup:
    if scenario.task.kind != "single":
        raise BadInput(f"scenario {scenario.name!r} is a {scenario.task.kind} task; use `tailbot plan multi`")
    pl = scenario.planner
    variant = variant or pl.variant
    if variant not in VARIANTS:
        raise BadInput(f"unknown planner variant {variant!r}; use one of {', '.join(VARIANTS)}")
    obj = scenario.object(scenario.task.object)
    goal = scenario.goal(scenario.task.goal)
    if not scenario.robots:
        raise BadInput(f"scenario {scenario.name!r} has no [[robots]]; add one to carry the tail")
    robot = scenario.robot(robot_id) if robot_id else scenario.robots[0]
    mdl = model if isinstance(model, Model) else load_model(model or pl.model, tail_length=robot.tail.length,
                                                            object_radius=obj.size)
    w = weights or Weights(pl.preferences.time, pl.preferences.accuracy, pl.preferences.safety)
    for nm, v in (("object pose", obj.pose), ("robot pose", robot.pose), ("goal position", goal.position),
                  ("preferences", (w.time, w.accuracy, w.safety))):
        _finite(nm, v)
    names = primitives or pl.primitives
    unknown = [n for n in names if n not in mdl.primitives]
    if unknown:
        raise BadInput(f"planner.primitives names unknown primitive(s) {', '.join(map(repr, unknown))}; the model "
                       f"{mdl.path} defines {', '.join(mdl.primitives)}: fix planner.primitives or the model file")
    actions = make_actions(mdl, tuple(names), senses)
    ws = Workspace.from_arena(scenario.arena)
    start = np.array(obj.pose, float)
    start[2] %= TWO_PI
    r = mdl.object_radius
    if not ws.points_free(start[None, :2], r)[0]:
        raise BadInput(f"object {obj.id} starts at ({start[0]:.2f}, {start[1]:.2f}) inside an obstacle or within "
                       f"{r:.3f} m of one or of the wall; move objects[].pose or the obstacle")
    rpose = np.array(robot.pose, float)
    if not ws.points_free(rpose[None, :2], mdl.robot.body_radius * 0.5)[0]:
        raise BadInput(f"robot {robot.id} starts at ({rpose[0]:.2f}, {rpose[1]:.2f}) inside an obstacle; "
                       "move robots[].pose")
    g = np.array([goal.position[0], goal.position[1]])
    if not ws.points_free(g[None], 0.0)[0] or ws.clearance(g[None])[0] < -goal.radius:
        raise BadInput(f"goal {goal.id} at {goal.position} lies inside an obstacle or outside the arena; "
                       "move goals[].position")
    if ws.clearance(g[None])[0] + goal.radius < r:
        raise BadInput(f"goal {goal.id}: no point within {goal.radius} m of {goal.position} fits the object; "
                       "move the goal or enlarge goals[].radius")
    region = GoalRegion(goal.position, goal.radius, goal.heading, heading_tolerance, term=pl.goal_term)
    cfg = TreeConfig(nodes=int(nodes or pl.nodes), particles=int(particles or pl.particles),
                     adjustable=variant != "simple", wall_slide=pl.wall_slide)
    if cfg.nodes < 2:
        raise BadInput(f"nodes must be >= 2, got {cfg.nodes}")
    return _Setup(model=mdl, ws=ws, actions=actions, cfg=cfg, goal=region, weights=w, start=start, robot=rpose,
                  variant=variant, seed=int(scenario.seed if seed is None else seed),
                  replan_threshold=pl.replan_threshold)


class Planner:
    """Plans once (`plan`), then hands out steps during execution (`next_step`)."""

    def __init__(self, scenario: Scenario, *, seed: int | None = None, nodes: int | None = None,
                 particles: int | None = None, variant: str | None = None, weights: Weights | None = None,
                 model: Model | str | None = None, heading_tolerance: float = math.pi / 2,
                 robot_id: str | None = None, senses: tuple[int, ...] | None = None,
                 primitives: tuple[str, ...] | None = None, replan_nodes: int | None = None,
                 reuse_radius: float = 0.05, max_replans: int = 20, margins: tuple[float, float] | None = None,
                 simplify: bool = True):
        """`margins` = (object, robot) clearance from obstacles in m that NEW_STATE demands of nominal paths
        (default TreeConfig's: none, the particles' risk is J3); `simplify` shortcuts the searched path."""
        self.s = _setup(scenario, seed=seed, nodes=nodes, particles=particles, variant=variant, weights=weights,
                        model=model, heading_tolerance=heading_tolerance, robot_id=robot_id, senses=senses,
                        primitives=primitives)
        if margins is not None:
            self.s = replace(self.s, cfg=replace(self.s.cfg, obstacle_margin=float(margins[0]),
                                                 robot_margin=float(margins[1])))
        self.rng = np.random.default_rng(self.s.seed)
        self.simplify = simplify
        self.replan_nodes = replan_nodes or max(2000, self.s.cfg.nodes // 4)
        self.reuse_radius = reuse_radius
        self.max_replans = max_replans
        self.replans = 0
        self.tree: Tree | None = None
        self._last_replan_at: np.ndarray | None = None   # observed object state of the last replan
        self.current: SinglePlan | None = None
        self._first: tuple[Tree, SinglePlan] | None = None
        self._k = 0
        self.avoided: list[Avoided] = []     # steps that moved the object less than their model predicts
        self._avoid_pending = False          # the next next_step replans afresh without them

    @property
    def model(self) -> Model:
        return self.s.model

    # ------------------------------------------------------------------------------------ planning
    def plan(self) -> SinglePlan:
        t0 = _time.perf_counter()
        s = self.s
        self.tree = build_tree(s.start, s.robot, s.ws, s.model, s.actions, s.cfg, self.rng,
                               goal=np.array([s.goal.position[0], s.goal.position[1], s.goal.heading or 0.0]),
                               goal_heading=s.goal.heading is not None)
        res = self._best(self.tree, s.weights)
        if res is None:
            raise BadInput(f"goal unreachable: none of {self.tree.n} tree nodes reached within {s.goal.radius} m"
                           + (f" and {s.goal.heading_tolerance:.2f} rad" if s.goal.heading is not None else "")
                           + " of the goal; raise planner.nodes (--nodes), enlarge goals[].radius or clear obstacles"
                           + self._why_stuck())
        plan = self._extract(self.tree, res, _time.perf_counter() - t0)
        self.current, self._k = plan, 0
        self._first = (self.tree, plan)
        return plan

    def _why_stuck(self) -> str:
        """When no primitive left the start: which primitive failed which check (applicability.py)."""
        if self.tree is None or self.tree.n > 1:
            return ""
        s = self.s
        res = applicability.assess(s.ws, s.model, s.actions, s.start, s.robot,
                                   object_margin=s.cfg.obstacle_margin, robot_margin=s.cfg.robot_margin,
                                   wall_slide=s.cfg.wall_slide)
        return "; no primitive applies from the start: " + applicability.explain(res)

    def reset(self) -> None:
        """Back to the first plan and its tree (e.g. to execute the same plan again)."""
        if self._first is not None:
            self.tree, self.current = self._first
        self._k = 0
        self.replans = 0
        self.avoided, self._avoid_pending = [], False

    def search(self, weights: Weights) -> SinglePlan:
        """Re-run SEARCH_PHASE on the built tree with other preferences (Figure 3.9's experiment)."""
        if self.tree is None:
            self.plan()
        t0 = _time.perf_counter()
        self.s = replace(self.s, weights=weights)
        res = self._best(self.tree, weights)
        if res is None:
            raise BadInput("goal unreachable in the built tree; raise planner.nodes (--nodes)")
        plan = self._extract(self.tree, res, _time.perf_counter() - t0)
        self.current, self._k = plan, 0
        return plan

    def _best(self, tree: Tree, weights: Weights, root: int = 0, allowed: np.ndarray | None = None) -> SearchResult | None:
        """SEARCH_PHASE, then (with `simplify`) the path shortened by re-propagated shortcuts."""
        s = self.s
        avoid = self._avoided_children(tree, root)
        if avoid is not None:
            allowed = ~avoid if allowed is None else allowed & ~avoid[: allowed.size]
        res = search(tree, s.goal, weights, root=root, allowed=allowed)
        if res is not None and self.simplify and len(res.path) > 2:
            # its own draws, seeded by the plan's seed and alpha: a search does not depend on the ones before
            rng = np.random.default_rng([s.seed, 29, root, *(int(round(v * 1e9)) for v in
                                                             (weights.time, weights.accuracy, weights.safety))])
            short = simplify_path(tree, res, s.ws, s.model, s.cfg, s.goal, weights, rng)
            # a shortcut from the root may bring back a step that moved nothing: keep the searched path then
            if avoid is None or not self._is_avoided(tree, int(short.path[1]), root):
                res = short
        return res

    # ------------------------------------------------------------------------ ineffective steps
    def judge(self, step: PlanStep, observed: Pose) -> dict | None:
        """After `step` ran: None when the object moved as its model allows, else what fell short (and the
        step is avoided: the next `next_step` replans from the observed state without it).

        Why: in paper_stuck_corner under the `lab` HIL the object did not move for 27 strikes while the
        replanning planner handed out the same strike (φ 4.53-4.58 rad) again and again: the model says
        that strike carries the object 0.8 m, the chain never reached it, and nothing told the planner.
        Test: the observed travel along the predicted displacement is shorter than predicted by more than
        AVOID_SIGMAS of the primitive's own σ along that direction (its covariance, not a fixed distance)."""
        r = shortfall(self.s.model, step, observed)
        if r is None or r["short"] <= AVOID_SIGMAS * r["sigma"]:
            return None
        prim = self.s.model.primitive(step.name)
        sense = -1 if step.rotation == "cw" else 1
        radius, dphi = same_step_tolerance(prim, sense, step.param)
        obs = np.asarray(observed, float)
        # "the same step" is the same primitive from where it started: it is avoided while the object is
        # still within `radius` of that start (a step that moved it on but short is not repeated from there)
        av = Avoided(at=_pose(step.object_before), name=step.name, sense=sense, phi=float(step.phi), radius=radius,
                     dphi=dphi)
        self.avoided.append(av)
        here = len(self._avoided_at(obs))
        self._avoid_pending = self._avoid_pending or here > 0
        return {**r, "radius": radius, "dphi": dphi, "avoided_here": here}

    def _avoided_at(self, obs: np.ndarray) -> list[Avoided]:
        return [a for a in self.avoided if math.hypot(obs[0] - a.at[0], obs[1] - a.at[1]) <= a.radius]

    def _matches(self, av: list[Avoided], name: str, sense: int, phi: float) -> bool:
        return any(a.name == name and a.sense == sense and abs(_wrap(phi - a.phi)) < a.dphi for a in av)

    def _is_avoided(self, tree: Tree, node: int, root: int) -> bool:
        a = tree.actions[int(tree.action[node])]
        return self._matches(self._avoided_at(tree.state[root]), a.primitive.name, a.sense, float(tree.phi[node]))

    def _avoided_children(self, tree: Tree, root: int) -> np.ndarray | None:
        """Mask of the subtrees under `root`'s children that repeat an avoided step from there (None: none)."""
        av = self._avoided_at(tree.state[root])
        if not av:
            return None
        n = tree.n
        kids = np.flatnonzero(tree.parent[:n] == root)
        bad = [int(k) for k in kids if self._matches(av, tree.actions[int(tree.action[k])].primitive.name,
                                                      tree.actions[int(tree.action[k])].sense, float(tree.phi[k]))]
        if not bad:
            return None
        mask = np.zeros(n, bool)
        mask[bad] = True
        for level in tree.children_order()[tree.depth[root] + 2:]:
            mask[level] |= mask[tree.parent[level]]
        return mask

    def _changed(self, step: PlanStep, obs: np.ndarray, robot: np.ndarray) -> PlanStep:
        """`step` if it is not an avoided one from here; else the same primitive turned by multiples of the
        avoided window (either side), then the other sense, the first whose object path, car and chain fit.
        Why: when no tree offers another first move, the step must still not go out unchanged."""
        av = self._avoided_at(obs)
        sense = -1 if step.rotation == "cw" else 1
        if not self._matches(av, step.name, sense, step.phi):
            return step
        prim = self.s.model.primitive(step.name)
        _, dphi = same_step_tolerance(prim, sense, step.param)
        senses = [sense] + ([-sense] if any(a.primitive is prim and a.sense == -sense for a in self.s.actions) else [])
        for k in range(int(math.pi / dphi) + 1):          # the smallest change first
            for sn in senses:
                for sign in (1, -1):
                    phi = float(np.mod(step.phi + sign * k * dphi, TWO_PI))
                    if self._matches(av, step.name, sn, phi):
                        continue
                    cand = self._aimed(step, obs, robot, phi, sn)
                    if self._clear(cand):
                        return cand
        return step

    def _extract(self, tree: Tree, res: SearchResult, dt: float) -> SinglePlan:
        s = self.s
        steps = []
        for i in res.path[1:]:
            par = int(tree.parent[i])
            a = tree.actions[int(tree.action[i])]
            w = tree.weights[i].astype(float)
            p = tree.particles[i].astype(float)
            mu = (w[:, None] * p[:, :2]).sum(0)
            sd = np.sqrt((w[:, None] * (p[:, :2] - mu) ** 2).sum(0))
            dth = np.mod(p[:, 2] - tree.state[i, 2] + math.pi, TWO_PI) - math.pi
            sth = float(np.sqrt((w * dth ** 2).sum()))
            before = _pose(tree.state[par])
            after = _pose(tree.state[i])
            motion = describe(a.primitive, before, float(tree.phi[i]), a.sense, float(tree.param[i]), s.model, after)
            # the u- word the tree validated (sweep.clear_words), not always the shortest
            pieces = sweep.clear_pieces(s.ws, tree.robot_end[par], motion.approach_pose, s.model.robot.turning_radius,
                                        s.model.robot.body_radius, s.cfg.robot_margin) if s.cfg.check_robot else None
            nav = navigation(_pose(tree.robot_end[par]), motion.approach_pose, s.model, pieces)
            nav_len = float(sum(p.length for p in pieces)) if pieces is not None else float(dubins.length(
                tree.robot_end[par][None], np.asarray(motion.approach_pose)[None], s.model.robot.turning_radius)[0])
            steps.append(PlanStep(
                name=a.primitive.name, phi=float(tree.phi[i]), rotation="cw" if a.sense < 0 else "ccw",
                param=float(tree.param[i]), object_before=before, object_after=after,
                robot_approach_pose=motion.approach_pose, robot_start_pose=_pose(tree.robot_start[i]),
                robot_end_pose=_pose(tree.robot_end[i]), duration=float(tree.time[i]), navigation=nav,
                motion=motion, cost_time=float(tree.time[i]), cost_accuracy=float(tree.acc[i]),
                cost_safety=float(tree.risk[i]), spread=(float(sd[0]), float(sd[1]), sth),
                navigation_length=nav_len))
        costs = PlanCosts(time=res.time_s, accuracy=res.accuracy, safety=res.safety, total=res.total,
                          goal_probability=res.goal_probability)
        root = res.path[0]
        return SinglePlan(steps=tuple(steps), predicted_final=_pose(tree.state[res.node]), costs=costs,
                          tree_nodes=tree.built or tree.n, planning_time_s=dt, variant=s.variant, seed=s.seed, weights=s.weights,
                          start=_pose(tree.state[root]), goal=s.goal, robot_start=_pose(tree.robot_end[root]))

    # ------------------------------------------------------------------------------------ execution
    def retry_step(self) -> None:
        """The next `next_step` returns the step just handed out again (re-based on the tracked state).

        Why: a primitive cut off by the environment (link loss, reboot, tracking loss) did not test the
        plan; the executive retries it once the car is back instead of moving on to the next one."""
        if self._k > 0:
            self._k -= 1

    def next_step(self, observed_object_state: Pose, robot_pose: Pose) -> PlanStep | None:
        """The step to execute now, given the tracked object and robot; None when the plan is done.

        adjustable variants re-aim phi from the observed object; the replanning variant first replans
        when the object is more than `replan_threshold` (m, heading weighted by 0.15 m/rad) off plan.
        """
        if self.current is None:
            self.plan()
        obs = np.asarray(observed_object_state, float)
        _finite("observed object state", obs)
        _finite("robot pose", robot_pose)
        steps = self.current.steps
        if self.s.variant == "adjustable+replanning":
            off = self._k < len(steps) and _pose_error(obs, steps[self._k].object_before) > self.s.replan_threshold
            unfinished = self._k >= len(steps) and not _at_goal(obs, self.s.goal)
            if self._avoid_pending:
                # the last step moved the object less than its model allows (judge): plan afresh from here,
                # its subtree left out (the replan budget does not stop this: the old plan would repeat it)
                self.replans += 1
                self._replan(obs, np.asarray(robot_pose, float), fresh=True)
                steps = self.current.steps
            elif (off or unfinished) and self.replans < self.max_replans:
                self.replans += 1
                self._replan(obs, np.asarray(robot_pose, float))
                steps = self.current.steps
        self._avoid_pending = False
        if self._k >= len(steps):
            return None
        robot = np.asarray(robot_pose, float)
        step = self._rebase(steps[self._k], obs, robot)
        self._k += 1
        if self.s.variant == "adjustable+replanning" and not self._clear(step) and self.replans < self.max_replans:
            # the re-aimed transition (observed object -> planned next state) would graze an obstacle:
            # plan afresh from here (a fresh tree's first step starts at the observed state)
            self.replans += 1
            before = self.current
            self._replan(obs, robot, fresh=True)
            if self.current is before:        # no plan from here: keep the step we had
                return step
            if self._k >= len(self.current.steps):
                return None
            step = self._rebase(self.current.steps[self._k], obs, robot)
            self._k += 1
        return self._changed(step, obs, robot) if self.avoided else step

    def _clear(self, step: PlanStep) -> bool:
        """The step's nominal object transition keeps the tree's clearance from obstacles ..."""
        s = self.s
        a, b = np.asarray(step.object_before[:2])[None], np.asarray(step.object_after[:2])[None]
        sense = np.array([-1 if step.rotation == "cw" else 1])
        prim = s.model.primitive(step.name)
        if not path_free(s.ws, prim, a, b, sense, s.model.object_radius, s.cfg.obstacle_margin)[0]:
            return False
        # ... and its car poses, paths and chain fit (applicability.car_fits)
        return not s.cfg.check_robot or applicability.car_fits(
            s.ws, s.model, Action(prim, int(sense[0])), step.object_before, step.phi, step.param, step.object_after,
            robot_margin=s.cfg.robot_margin)

    def _rebase(self, step: PlanStep, obs: np.ndarray, robot: np.ndarray) -> PlanStep:
        """The step recomputed from where the object and robot really are."""
        s = self.s
        prim = s.model.primitive(step.name)
        sense = -1 if step.rotation == "cw" else 1
        phi = step.phi
        slide = s.cfg.wall_slide and prim.motion in walls.THROWN
        if s.variant != "simple":
            mu = prim.nominal(np.array([step.param]), sense)[0]
            # a strike planned into a wall is aimed where it was thrown, not where it slides to (walls.py)
            aim = (walls.aim_point(s.ws.half, s.model.object_radius, prim.motion, step.object_before, step.phi, mu,
                                   step.object_after) if slide else np.asarray(step.object_after, float)[:2])
            tgt = aim - obs[:2]
            if np.hypot(*tgt) > 1e-6:
                phi = float(np.mod(math.atan2(tgt[1], tgt[0]) - math.atan2(mu[1], mu[0]), TWO_PI))
        return self._aimed(step, obs, robot, phi, sense)

    def _aimed(self, step: PlanStep, obs: np.ndarray, robot: np.ndarray, phi: float, sense: int) -> PlanStep:
        """`step` from the observed object with push direction `phi` and sense `sense` (geometry, prediction)."""
        s = self.s
        prim = s.model.primitive(step.name)
        slide = s.cfg.wall_slide and prim.motion in walls.THROWN
        before = _pose(obs)
        disp = prim.nominal(np.array([step.param]), sense)[0]
        c, sn = math.cos(phi), math.sin(phi)
        after = (obs[0] + c * disp[0] - sn * disp[1], obs[1] + sn * disp[0] + c * disp[1],
                 float(np.mod(obs[2] + disp[2], TWO_PI)))
        if slide:
            after = _pose(walls.deflect(s.ws.half, s.model.object_radius, obs[None], np.asarray(after)[None])[0])
        motion = describe(prim, before, phi, sense, step.param, s.model, after)
        nav = navigation(_pose(robot), motion.approach_pose, s.model)
        nav_len = float(dubins.length(robot[None], np.asarray(motion.approach_pose)[None],
                                      s.model.robot.turning_radius)[0])
        duration = step.duration + (nav_len - step.navigation_length) / s.model.robot.nav_speed
        start = prim.start_pose(np.asarray(before)[None], np.array([phi]), np.array([sense]))[0]
        return replace(step, phi=phi, rotation="cw" if sense < 0 else "ccw", object_before=before, object_after=after,
                       robot_approach_pose=motion.approach_pose, robot_start_pose=_pose(start),
                       robot_end_pose=motion.end_pose, navigation=nav, motion=motion, duration=duration,
                       navigation_length=nav_len)

    def _replan(self, obs: np.ndarray, robot: np.ndarray, fresh: bool = False) -> None:
        s = self.s
        t0 = _time.perf_counter()
        tree = self.tree
        res = None
        # replanning again from where the last replan started means its plan's first step did
        # nothing (e.g. a strike whose chain caught an obstacle): the same tree would give the same
        # step forever, so grow a fresh one (the rng has moved on)
        stuck = self._last_replan_at is not None and _pose_error(obs, _pose(self._last_replan_at)) < STUCK_RADIUS
        self._last_replan_at = obs.copy()
        if tree is not None and not stuck and not fresh:
            w = s.cfg.theta_weight
            d = np.linalg.norm(embed(tree.state[: tree.built or tree.n], w) - embed(obs[None], w), axis=1)
            anchor = int(np.argmin(d))
            if d[anchor] <= self.reuse_radius:
                res = self._best(tree, s.weights, root=anchor, allowed=subtree_mask(tree, anchor))
                if res is not None and len(res.path) < 2 and not _at_goal(obs, s.goal):
                    res = None      # the old subtree's best is to stay put, short of the goal: grow afresh
        if res is None:
            cfg = replace(s.cfg, nodes=self.replan_nodes)
            tree = build_tree(obs, robot, s.ws, s.model, s.actions, cfg, self.rng,
                              goal=np.array([s.goal.position[0], s.goal.position[1], s.goal.heading or 0.0]),
                              goal_heading=s.goal.heading is not None)
            res = self._best(tree, s.weights)
            if res is None or (len(res.path) < 2 and not _at_goal(obs, s.goal) and self.current is not None):
                return          # keep the old plan; the adjustable re-aiming still applies
            self.tree = tree
        self.current = self._extract(tree, res, _time.perf_counter() - t0)
        self._k = 0


STUCK_RADIUS = 0.02     # m (heading weighted): a replan from within this of the last one is "stuck"
# A step fell short when the object's travel along the predicted displacement is short of it by more than
# this many of the primitive's σ along that direction (one-sided: 2.3 % of the model's own outcomes), and two
# steps are "the same" when their predicted landing points are within this many lateral σ of each other.
AVOID_SIGMAS = 2.0


@dataclass(frozen=True)
class Avoided:
    """A step that moved the object less than its model predicts: not to be sent again unchanged from
    within `radius` of `at` (same primitive and sense, push direction within `dphi` of `phi`)."""

    at: Pose
    name: str
    sense: int
    phi: float
    radius: float       # m
    dphi: float         # rad


def _cov_xy(prim, sense: int) -> np.ndarray:
    """The primitive's (x, y) displacement covariance in its frame (m²), mirrored for `sense`."""
    cov = np.array(prim.cov, float)[:2, :2]
    if prim.kind == "table" and prim.table is not None and not cov.any():
        cov = np.cov(np.asarray(prim.table, float)[:, :2].T)
    if sense != prim.measured_sense:
        cov = cov * np.array([[1.0, -1.0], [-1.0, 1.0]])
    return cov


def same_step_tolerance(prim, sense: int, param: float) -> tuple[float, float]:
    """(radius m, dphi rad) within which a step of `prim` is the same step: AVOID_SIGMAS of the model's
    lateral σ (across the mean displacement), as a start offset and as the turn of the landing point."""
    mu = prim.nominal(np.array([param]), sense)[0, :2]
    length = float(np.hypot(*mu))
    if length < 1e-6:
        return STUCK_RADIUS, math.pi
    n = np.array([-mu[1], mu[0]]) / length
    lat = float(np.sqrt(max(n @ _cov_xy(prim, sense) @ n, 0.0)))
    dphi = min(AVOID_SIGMAS * lat / length, math.pi)
    return max(AVOID_SIGMAS * lat, STUCK_RADIUS), max(dphi, math.radians(1.0))


def shortfall(model: Model, step: PlanStep, observed: Pose) -> dict | None:
    """How far the object's observed travel fell short of the step's predicted displacement, along it,
    with the primitive's σ in that direction (its covariance rotated by φ); None for a step predicted
    not to move the object."""
    b = np.asarray(step.object_before, float)[:2]
    pred = np.asarray(step.object_after, float)[:2] - b
    length = float(np.hypot(*pred))
    if length < 1e-6:
        return None
    u = pred / length
    seen = np.asarray(observed, float)[:2] - b
    prim = model.primitive(step.name)
    c, sn = math.cos(step.phi), math.sin(step.phi)
    rot = np.array([[c, -sn], [sn, c]])
    cov = rot @ _cov_xy(prim, -1 if step.rotation == "cw" else 1) @ rot.T
    sigma = float(np.sqrt(max(u @ cov @ u, 0.0)))
    along = float(seen @ u)
    return {"predicted": length, "moved": float(np.hypot(*seen)), "along": along, "short": length - along,
            "sigma": sigma}


def plan_single(scenario: Scenario, *, seed: int | None = None, nodes: int | None = None,
                particles: int | None = None, variant: str | None = None, weights: Weights | None = None,
                model: Model | str | None = None, heading_tolerance: float = math.pi / 2,
                senses: tuple[int, ...] | None = None, primitives: tuple[str, ...] | None = None) -> SinglePlan:
    """Build the particle RRT for the scenario's single-object task and return the best plan."""
    return Planner(scenario, seed=seed, nodes=nodes, particles=particles, variant=variant, weights=weights,
                   model=model, heading_tolerance=heading_tolerance, senses=senses, primitives=primitives).plan()


def _pose(a) -> Pose:
    return (float(a[0]), float(a[1]), float(a[2]))


def _pose_error(a: np.ndarray, b: Pose, w: float = 0.15) -> float:
    dth = abs((a[2] - b[2] + math.pi) % TWO_PI - math.pi)
    return float(math.hypot(a[0] - b[0], a[1] - b[1]) + w * dth)


def _wrap(a: float) -> float:
    return (a + math.pi) % TWO_PI - math.pi


def _at_goal(obs: np.ndarray, goal: GoalRegion) -> bool:
    ok = math.hypot(obs[0] - goal.position[0], obs[1] - goal.position[1]) <= goal.radius
    if goal.heading is not None:
        ok &= abs((obs[2] - goal.heading + math.pi) % TWO_PI - math.pi) <= goal.heading_tolerance
    return bool(ok)


__all__ = ["Planner", "PlanStep", "Avoided", "shortfall", "same_step_tolerance", "AVOID_SIGMAS", "SinglePlan", "PlanCosts", "plan_single", "Weights", "GoalRegion",
           "TIME_SCALE"]

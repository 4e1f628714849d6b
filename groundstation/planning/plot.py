"""Plot of a single-object plan like Figures 3.8/3.9: tree, object path, robot paths by phase, obstacles."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from groundstation.planning import dubins
from groundstation.planning.motion import trace
from groundstation.planning.planner import SinglePlan
from groundstation.planning.rrt import Tree
from groundstation.scenario import Scenario

PHASE_COLOURS = {"u-": "tab:green", "u": "tab:purple", "u+": "tab:orange"}


def plot_plan(plan: SinglePlan, tree: Tree | None, scenario: Scenario, path: str | Path,
              max_edges: int = 20000) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Polygon

    fig, ax = plt.subplots(figsize=(9, 7.5))
    hw, hh = scenario.arena.size[0] / 2, scenario.arena.size[1] / 2
    ax.add_patch(Polygon([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]], closed=True, fill=False, lw=1.5))
    for ob in scenario.arena.obstacles:
        ax.add_patch(Polygon(ob.polygon, closed=True, color="black"))
    if tree is not None and tree.n > 1:
        idx = np.arange(1, tree.n)
        if idx.size > max_edges:
            idx = np.random.default_rng(0).choice(idx, max_edges, replace=False)
        segs = np.stack([tree.state[tree.parent[idx], :2], tree.state[idx, :2]], axis=1)
        ax.add_collection(LineCollection(segs, colors="0.8", linewidths=0.3, zorder=1))
    rho = None
    robot = plan.robot_start
    for step in plan.steps:
        # u-: Dubins navigation to the approach pose, then the primitive's own segments
        if rho is None:
            arc = step.navigation[0].segment if step.navigation and step.navigation[0].kind == "ARC" else None
            rho = math.dist(robot[:2], (arc.x, arc.y)) if arc is not None else 0.3
        nav = dubins.shortest(np.asarray(robot)[None], np.asarray(step.robot_approach_pose)[None], rho)
        pts = dubins.sample_poses(nav, 40)[0]
        ax.plot(pts[:, 0], pts[:, 1], color=PHASE_COLOURS["u-"], lw=1.0, zorder=3)
        for phase, p in trace(step.robot_approach_pose, step.motion.segments):
            ax.plot(p[:, 0], p[:, 1], color=PHASE_COLOURS.get(phase, "k"), lw=1.2 if phase == "u" else 1.0, zorder=3)
        robot = step.robot_end_pose
    obj = np.array([plan.start] + [s.object_after for s in plan.steps])
    ax.plot(obj[:, 0], obj[:, 1], "k-", lw=2, zorder=4)
    for k, step in enumerate(plan.steps, 1):
        # per-step predicted collision probability (J3 share), where there is one worth reading
        if step.cost_safety >= 0.005:
            mx, my = (obj[k - 1, 0] + obj[k, 0]) / 2, (obj[k - 1, 1] + obj[k, 1]) / 2
            ax.annotate(f"{k}: risk {step.cost_safety:.2f}", (mx, my), fontsize=7, color="tab:red", zorder=7,
                        xytext=(4, 4), textcoords="offset points")
    ax.plot(obj[:, 0], obj[:, 1], "ko", ms=3, zorder=5)
    for x, y, th in obj:
        ax.plot([x, x + 0.08 * math.cos(th)], [y, y + 0.08 * math.sin(th)], "r-", lw=1, zorder=5)
    g = plan.goal
    ax.add_patch(Circle(g.position, g.radius, fill=False, ls="--", color="tab:blue", zorder=2))
    ax.plot(*plan.start[:2], "bs", ms=7, zorder=6, label="start")
    ax.plot(*g.position, "b*", ms=12, zorder=6, label="goal")
    names = [s.name for s in plan.steps]
    counts = ", ".join(f"{n} x{names.count(n)}" for n in dict.fromkeys(names))
    c = plan.costs
    w = plan.weights
    ax.set_title(f"{scenario.name}: {counts}  (alpha time {w.time:g}, accuracy {w.accuracy:g}, safety {w.safety:g})\n"
                 f"time {c.time:.0f} s, accuracy {c.accuracy:.2f}, collision probability (J3) {c.safety:.2f}; "
                 f"{plan.tree_nodes} nodes, {plan.planning_time_s:.1f} s")
    for phase, col in PHASE_COLOURS.items():
        ax.plot([], [], color=col, label={"u-": "u- (initialise)", "u": "u (move object)", "u+": "u+ (terminate)"}[phase])
    ax.legend(loc="upper right", fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlim(-hw - 0.05, hw + 0.05)
    ax.set_ylim(-hh - 0.05, hh + 0.05)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(str(path), dpi=110)
    plt.close(fig)

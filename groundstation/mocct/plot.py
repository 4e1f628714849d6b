"""Draw a MOCCT plan like the dissertation's Figures 4.2/4.12: one panel per state over the arena."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Polygon, Rectangle  # noqa: E402

from groundstation.mocct.plan import MultiPlan  # noqa: E402
from groundstation.scenario import Scenario  # noqa: E402

ROLE_COLOUR = {1: "tab:blue", 2: "tab:red"}


def plot_plan(plan: MultiPlan, sc: Scenario, path: str | Path) -> Path:
    """Panels: initial graph, then each joint step (arrows: blue solo, red pair; braces = bundles)."""
    panels = len(plan.steps) + 1
    cols = min(panels, 3)
    rows = (panels + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4.2 * rows), squeeze=False)
    w, h = sc.arena.size
    goal_ids = {g.id for g in sc.goals}
    robot_ids = {r.id for r in sc.robots}
    labels = {o.id: o.labels for o in sc.objects}
    for idx in range(rows * cols):
        ax = axes[idx // cols][idx % cols]
        if idx >= panels:
            ax.axis("off")
            continue
        ax.add_patch(Rectangle((-w / 2, -h / 2), w, h, fill=False, lw=1.0, ec="0.4"))
        for ob in sc.arena.obstacles:
            ax.add_patch(Polygon(ob.polygon, closed=True, fc="0.6", ec="0.3"))
        bundles = plan.bundles[idx] if idx < len(plan.bundles) else {}
        for sid, (x, y) in plan.sites.items():
            if sid in goal_ids:
                ax.plot(x, y, marker="s", ms=13, mfc="none", mec="k", mew=1.5)
            elif sid in robot_ids:
                ax.plot(x, y, marker="^", ms=7, color="0.5")
            else:
                ax.plot(x, y, marker="o", ms=9, mfc="none", mec="tab:green", mew=1.5)
            ax.annotate(sid, (x, y), xytext=(4, -10), textcoords="offset points", fontsize=7, color="0.3")
            objs = bundles.get(sid)
            if objs:
                colour = "deeppink" if any("PINK" in labels.get(o, ()) for o in objs) else "goldenrod"
                ax.annotate("{" + ",".join(objs) + "}", (x, y), xytext=(4, 5), textcoords="offset points",
                            fontsize=7, color=colour)
        if idx == 0:
            ax.set_title(f"{sc.name}: initial ({plan.algo}, {plan.mode})", fontsize=9)
        else:
            step = plan.steps[idx - 1]
            for a in step:
                if a.op not in ("transit", "transfer") or len(a.path) < 2:
                    continue
                colour = ROLE_COLOUR.get(len(a.robots), "k")
                style = "-" if a.op == "transfer" else ":"
                xs, ys = zip(*a.path, strict=True)
                ax.plot(xs[:-1], ys[:-1], style, color=colour, lw=1.2)
                ax.annotate("", xy=a.path[-1], xytext=a.path[-2],
                            arrowprops={"arrowstyle": "->", "color": colour, "ls": style, "lw": 1.3})
                if a.op == "transfer":
                    mx, my = (a.path[0][0] + a.path[-1][0]) / 2, (a.path[0][1] + a.path[-1][1]) / 2
                    ax.text(mx, my, "+".join(a.robots), fontsize=7, color=colour)
            docks = [a for a in step if a.op == "dock"]
            for a in docks:
                ax.plot(*a.path[0], marker="*", ms=11, color="tab:red")
            ax.set_title(f"step {idx}: cost {plan.step_costs[idx - 1]:.2f} m", fontsize=9)
        ax.set_xlim(-w / 2 - 0.1, w / 2 + 0.1)
        ax.set_ylim(-h / 2 - 0.1, h / 2 + 0.1)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
    fig.suptitle(f"total cost {plan.cost:.2f} m; blue = solo robot, red = pair (★ dock); dotted = transit",
                 fontsize=9)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out

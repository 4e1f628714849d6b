"""Run report PNGs (matplotlib Agg): trajectories over the arena, planned-vs-actual cost.

Like the dissertation's Figs 3.13 and 4.11: the arena outline and obstacles, goals with their
tolerance circles, each object's path (start ring, end dot) and each robot's path, optionally the
planned object path dashed; a second figure compares planned and executed cost per primitive.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.scenario import Scenario

Track = np.ndarray   # (n, 3) x, y, theta


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def tracks_from_events(events: Iterable[Mapping[str, Any]]) -> dict[str, Track]:
    """Per-entity (n, 3) tracks from event-log records `{"kind": "poses", "entities": {id: [x, y, th]}}`."""
    acc: dict[str, list[list[float]]] = {}
    for e in events:
        if e.get("kind") != "poses":
            continue
        for eid, pose in (e.get("entities") or {}).items():
            if pose is not None and len(pose) >= 2:
                acc.setdefault(eid, []).append([float(pose[0]), float(pose[1]),
                                                float(pose[2]) if len(pose) > 2 else 0.0])
    return {k: np.asarray(v, float) for k, v in acc.items()}


def trajectory_figure(path: str | Path, scenario: Scenario, tracks: Mapping[str, Track],
                      planned: Mapping[str, Track] | None = None, title: str = "") -> Path:
    """Arena, obstacles, goals and every entity's track; robots solid thin, objects thick."""
    plt = _plt()
    w, h = scenario.arena.size
    fig, ax = plt.subplots(figsize=(7.5, 7.5 * h / w + 0.6), dpi=110)
    ax.add_patch(plt.Rectangle((-w / 2, -h / 2), w, h, fill=False, lw=1.5, color="k"))
    for ob in scenario.arena.obstacles:
        ax.add_patch(plt.Polygon(np.asarray(ob.polygon), closed=True, color="0.45", alpha=0.8))
    for g in scenario.goals:
        ax.add_patch(plt.Circle(g.position, g.radius, fill=False, ls="--", color="tab:green"))
        ax.plot(*g.position, marker="*", ms=12, color="tab:green")
        ax.annotate(g.id, g.position, textcoords="offset points", xytext=(6, 6), color="tab:green")
    robots = {r.id for r in scenario.robots}
    objects = {o.id for o in scenario.objects}
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (eid, tr) in enumerate(sorted(tracks.items())):
        tr = np.asarray(tr, float)
        if tr.ndim != 2 or tr.shape[0] == 0:
            continue
        c = colors[i % len(colors)]
        if eid in objects:
            ax.plot(tr[:, 0], tr[:, 1], "-", lw=2.5, color=c, label=f"object {eid}")
            ax.plot(tr[0, 0], tr[0, 1], "o", mfc="none", ms=10, color=c)
            ax.plot(tr[-1, 0], tr[-1, 1], "o", ms=7, color=c)
        else:
            kind = "robot" if eid in robots else "entity"
            ax.plot(tr[:, 0], tr[:, 1], "-", lw=0.9, alpha=0.8, color=c, label=f"{kind} {eid}")
            ax.quiver(tr[-1, 0], tr[-1, 1], np.cos(tr[-1, 2]), np.sin(tr[-1, 2]), color=c, scale=25, width=0.004)
    for eid, tr in (planned or {}).items():
        tr = np.asarray(tr, float)
        if tr.size:
            ax.plot(tr[:, 0], tr[:, 1], "--", lw=1.2, color="tab:purple", label=f"planned {eid}")
    ax.set_xlim(-w / 2 - 0.1, w / 2 + 0.1)
    ax.set_ylim(-h / 2 - 0.1, h / 2 + 0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or scenario.name)
    ax.legend(loc="upper right", fontsize=8)
    return _save(fig, path, plt)


def cost_figure(path: str | Path, planned: Sequence[float], actual: Sequence[float],
                labels: Sequence[str] | None = None, title: str = "planned vs actual cost") -> Path:
    """Bars per step (planned, actual) plus cumulative lines: where the model under-estimates."""
    if len(planned) != len(actual):
        raise ValueError(f"planned ({len(planned)}) and actual ({len(actual)}) costs differ in length")
    plt = _plt()
    n = len(planned)
    x = np.arange(n)
    labels = list(labels) if labels is not None else [str(i + 1) for i in range(n)]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4), dpi=110)
    a1.bar(x - 0.2, planned, 0.4, label="planned")
    a1.bar(x + 0.2, actual, 0.4, label="actual")
    a1.set_xticks(x, labels, rotation=45 if n > 8 else 0)
    a1.set_ylabel("cost")
    a1.legend()
    a2.plot(np.cumsum(planned), "o-", label="planned")
    a2.plot(np.cumsum(actual), "s-", label="actual")
    a2.set_xlabel("step")
    a2.set_ylabel("cumulative cost")
    a2.legend()
    fig.suptitle(title)
    return _save(fig, path, plt)


def write_report(out_dir: str | Path, scenario: Scenario, tracks: Mapping[str, Track],
                 planned: Mapping[str, Track] | None = None,
                 costs: tuple[Sequence[float], Sequence[float], Sequence[str]] | None = None) -> list[Path]:
    """report.png (trajectories) and, with `costs` = (planned, actual, labels), cost.png."""
    out = Path(out_dir)
    files = [trajectory_figure(out / "report.png", scenario, tracks, planned)]
    if costs is not None:
        files.append(cost_figure(out / "cost.png", *costs))
    return files


def _save(fig: Any, path: str | Path, plt: Any) -> Path:
    p = Path(path)
    fig.tight_layout()
    fig.savefig(p)
    plt.close(fig)
    return p

"""The dissertation's figure forms for a study: final object poses near the goal per cell
(Figures 3.11–3.13, orientation as a red line) and time / error bars with min–max (Figure 3.14)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def final_poses(path: Path, cells: Sequence[str], records: Sequence[dict[str, Any]], goal: tuple[float, float],
                radius: float) -> Path:
    plt = _plt()
    n = len(cells)
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), dpi=100, squeeze=False)
    for ax, label in zip(axes.flat, cells, strict=False):
        ax.add_patch(plt.Circle(goal, radius, fill=False, ls="--", color="tab:green"))
        ax.plot(*goal, marker="*", ms=10, color="tab:green")
        for r in records:
            if r["cell"] != label or not r.get("final"):
                continue
            x, y, th = r["final"][:3]
            ax.plot([x], [y], "o", ms=7, mfc="none", color="tab:blue")
            ax.plot([x, x + 0.08 * math.cos(th)], [y, y + 0.08 * math.sin(th)], color="tab:red", lw=1.2)
        ax.set_xlim(goal[0] - 0.6, goal[0] + 0.6)
        ax.set_ylim(goal[1] - 0.6, goal[1] + 0.6)
        ax.set_aspect("equal")
        ax.set_title(label, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def time_error_bars(path: Path, cells: Sequence[dict[str, Any]]) -> Path:
    plt = _plt()
    labels = [c["cell"] for c in cells]
    x = range(len(cells))
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(max(6.0, 0.9 * len(cells)), 6.5), dpi=100, sharex=True)

    def bars(ax: Any, key: str, scale: float) -> list[float]:
        m = [(c[key]["mean"] or 0.0) * scale for c in cells]
        lo = [m[i] - (c[key]["min"] or 0.0) * scale for i, c in enumerate(cells)]
        hi = [(c[key]["max"] or 0.0) * scale - m[i] for i, c in enumerate(cells)]
        ax.bar([i - 0.2 for i in x], m, 0.4, yerr=[lo, hi], capsize=3, color="tab:red", label="HIL (mean, min–max)")
        return m

    bars(a1, "time_s", 1.0)
    a1.bar([i + 0.2 for i in x], [c["predicted_time_s"] or 0.0 for c in cells], 0.4, color="tab:blue",
           label="model prediction")
    a1.set_ylabel("execution time (s)")
    a1.legend(fontsize=7)
    bars(a2, "error_m", 100.0)
    a2.set_ylabel("error from the goal (cm)")
    a2.set_xticks(list(x))
    a2.set_xticklabels(labels, rotation=35, ha="right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def primitive_scatter(path: Path, cells: Sequence[dict[str, Any]], records: Sequence[dict[str, Any]]) -> Path:
    """Figure 3.20's form: each run's final object position (primitive frame, object from the origin)
    per cell, one panel per primitive, with the dissertation's mean ± σ as a cross of the cell's colour."""
    plt = _plt()
    prims = sorted({c["primitive"] for c in cells})
    fig, axes = plt.subplots(1, len(prims), figsize=(5.0 * len(prims), 4.4), dpi=100, squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, prim in zip(axes.flat, prims, strict=True):
        ax.plot([0], [0], "k+", ms=10)
        for i, c in enumerate(cc for cc in cells if cc["primitive"] == prim):
            col = colours[i % len(colours)]
            pts = [r["displacement"] for r in records if r["cell"] == c["cell"] and r.get("displacement")]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "o", ms=4, color=col, mfc="none", label=c["cell"])
            ref = c["reference"]
            if "x_mean" in ref:
                ax.errorbar([ref["x_mean"]], [ref.get("y_mean", 0.0)], xerr=[ref.get("x_std", 0.0)],
                            yerr=[ref.get("y_std", 0.0)], fmt="s", ms=5, color=col, capsize=3)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{prim}: runs (o) and the dissertation's mean ± σ (■)", fontsize=8)
        ax.set_xlabel("x along φ (cm)")
        ax.set_ylabel("y (cm)")
        ax.legend(fontsize=6)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plan_times(path: Path, cells: Sequence[dict[str, Any]]) -> Path:
    """Median planning time (log scale, max as the error bar) and expanded states per cell."""
    plt = _plt()
    x = list(range(len(cells)))
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(max(6.0, 0.45 * len(cells)), 6.5), dpi=100, sharex=True)
    med = [c["time_median_s"] or 0.0 for c in cells]
    hi = [((c["time_s"]["max"] or 0.0) - m) for c, m in zip(cells, med, strict=True)]
    colour = {"exact": "tab:gray", "basic": "tab:blue", "ons": "tab:red", "anytime": "tab:green"}
    cols = [colour.get(c["algorithm"], "tab:purple") for c in cells]
    a1.bar(x, med, yerr=[[0.0] * len(cells), hi], color=cols, capsize=2)
    a1.set_yscale("log")
    a1.set_ylabel("planning time (s, median; bar: max)")
    a2.bar(x, [c["expanded_median"] or 0 for c in cells], color=cols)
    a2.set_yscale("log")
    a2.set_ylabel("states expanded (median)")
    a2.set_xticks(x)
    a2.set_xticklabels([c["cell"] for c in cells], rotation=60, ha="right", fontsize=6)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path

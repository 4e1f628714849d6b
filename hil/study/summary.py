"""Per-cell statistics of a study, in the dissertation's terms, and the Markdown table.

Precision: how consistent the final positions are (RMS distance from their mean); accuracy: the
distance of their mean from the goal (Kim 2017, §3.5.3). Times are simulated execution seconds.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from hil.study.spec import Study


def _stats(xs: Sequence[float]) -> dict[str, float | None]:
    if not xs:
        return {"mean": None, "std": None, "min": None, "max": None}
    a = np.asarray(xs, float)
    return {"mean": round(float(a.mean()), 4), "std": round(float(a.std(ddof=1)) if len(a) > 1 else 0.0, 4),
            "min": round(float(a.min()), 4), "max": round(float(a.max()), 4)}


def summarise(study: Study, records: Sequence[dict[str, Any]], goal: tuple[float, float]) -> list[dict[str, Any]]:
    out = []
    for cell in study.cells:
        rs = [r for r in records if r["cell"] == cell.label]
        finals = np.asarray([r["final"][:2] for r in rs if r.get("final")], float).reshape(-1, 2)
        mean = finals.mean(axis=0) if len(finals) else None
        mix = Counter(p for r in rs for p in r.get("primitives", []))
        pred = [r["predicted_time_s"] for r in rs if r.get("predicted_time_s") is not None]
        out.append({
            "cell": cell.label, "trials": len(rs), "failed_trials": sum(1 for r in rs if not r.get("ok", True)),
            "successes": sum(1 for r in rs if r.get("success")),
            "time_s": _stats([r["time_s"] for r in rs if r.get("time_s") is not None]),
            "error_m": _stats([r["error"] for r in rs if r.get("error") is not None]),
            "precision_m": round(float(np.sqrt(((finals - mean) ** 2).sum(axis=1).mean())), 4) if mean is not None else None,
            "accuracy_m": round(math.hypot(mean[0] - goal[0], mean[1] - goal[1]), 4) if mean is not None else None,
            "primitive_mix": {k: round(v / max(1, len(rs)), 2) for k, v in sorted(mix.items())},
            "collision_rate": round(sum(1 for r in rs if r.get("collision")) / len(rs), 3) if rs else None,
            "arrival_rate": round(sum(1 for r in rs if r.get("arrived")) / len(rs), 3) if rs else None,
            "predicted_time_s": round(float(np.mean(pred)), 2) if pred else None,
            "reference": cell.reference,
        })
    return out


def _f(v: Any, nd: int = 2) -> str:
    return "–" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))


def markdown(study: Study, cells: Sequence[dict[str, Any]]) -> str:
    """The summary table; the dissertation's figures (where the study gives them) in brackets."""
    lines = [f"# Study {study.name}", "", study.description, "",
             f"{study.trials} trials per cell, scenario `{study.scenario}`, seeds {study.seed}..."
             f"{study.seed + study.trials - 1} in every cell. Times are simulated execution seconds; the "
             "dissertation's figure, where it gives one, in [brackets].", "",
             "| cell | ok | time μ (σ) s | predicted s | error mean (min–max) m | precision m | accuracy m "
             "| collisions | arrivals | primitives per trial |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in cells:
        ref = c["reference"]
        t, e = c["time_s"], c["error_m"]
        tref = f" [{ref['time_mean']:.1f} ({ref.get('time_std', 0):.1f})]" if "time_mean" in ref else ""
        cref = f" [{ref['collision_rate']:.0%}]" if "collision_rate" in ref else ""
        aref = f" [{ref['arrival_rate']:.0%}]" if "arrival_rate" in ref else ""
        eref = f" [{ref['error_mean']:.2f}]" if "error_mean" in ref else ""
        mix = ", ".join(f"{k} {v:g}" for k, v in c["primitive_mix"].items()) or "–"
        lines.append(
            f"| {c['cell']} | {c['successes']}/{c['trials']} | {_f(t['mean'], 1)} ({_f(t['std'], 1)}){tref} | "
            f"{_f(c['predicted_time_s'], 1)} | {_f(e['mean'])} ({_f(e['min'])}–{_f(e['max'])}){eref} | "
            f"{_f(c['precision_m'])} | {_f(c['accuracy_m'])} | {_f(c['collision_rate'])}{cref} | "
            f"{_f(c['arrival_rate'])}{aref} | {mix} |")
    return "\n".join(lines) + "\n"

"""Per-cell and per-trial statistics of a multi-object execution study (Kim 2017 chapter 4 in the HIL).

Why per trial too: the random family's instances differ (n, m, formula shape), so a cell's success
rate alone hides which instances fail and why; the per-trial table names each instance, how many
objects ended in each goal and the run's reason.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

from hil.study.spec import Study
from hil.study.summary import _f, _stats


def summarise_multi(study: Study, records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for cell in study.cells:
        rs = [r for r in records if r["cell"] == cell.label]
        ok = [r for r in rs if r.get("success")]
        out.append({
            "cell": cell.label, "trials": len(rs), "failed_trials": sum(1 for r in rs if not r.get("ok", True)),
            "successes": len(ok), "success_rate": round(len(ok) / len(rs), 3) if rs else None,
            "time_s": _stats([r["time_s"] for r in ok if r.get("time_s") is not None]),
            "failures_per_trial": round(sum(r.get("failures") or 0 for r in rs) / max(1, len(rs)), 2),
            "replans_per_trial": round(sum(r.get("replans") or 0 for r in rs) / max(1, len(rs)), 2),
            "shapes": dict(Counter(str(r.get("instance", "")).split("-")[1] if str(r.get("instance", "")).startswith(
                "lab-") else r.get("instance", "") for r in rs)),
            "reasons": dict(Counter(r.get("reason", "") for r in rs if not r.get("success"))),
            "reference": cell.reference,
        })
    return out


def markdown_multi(study: Study, cells: Sequence[dict[str, Any]], records: Sequence[dict[str, Any]]) -> str:
    lines = [f"# Study {study.name}", "", study.description, "",
             f"{study.trials} trials per cell, seeds {study.seed}...{study.seed + study.trials - 1} (instance and HIL "
             "seed). Success = the goal formula holds on the final (physics) poses and the plan ran to its end. "
             "Times are simulated seconds of the successful runs.", "",
             "| cell | delivered in full | time μ (σ) s | failures per trial | replans per trial |",
             "| --- | --- | --- | --- | --- |"]
    for c in cells:
        ref = c["reference"]
        t = c["time_s"]
        sref = f" [{ref['success_rate']:.0%}]" if "success_rate" in ref else ""
        tref = f" [{ref['time_mean']:.0f}]" if "time_mean" in ref else ""
        lines.append(f"| {c['cell']} | {c['successes']}/{c['trials']}{sref} | {_f(t['mean'], 1)} ({_f(t['std'], 1)})"
                     f"{tref} | {c['failures_per_trial']:g} | {c['replans_per_trial']:g} |")
    lines += ["", "| cell | seed | instance | formula | ok | objects at goals | moved | time s | failures | "
              "replans | plan | reason |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in records:
        at = ", ".join(f"{g} {n}" for g, n in (r.get("at_goals") or {}).items())
        plan = f"{r.get('plan_algo')} {_f(r.get('planned_steps'))} steps"
        lines.append(f"| {r['cell']} | {r.get('seed')} | {r.get('instance', '–')} | `{r.get('formula', '')}` | "
                     f"{'yes' if r.get('success') else 'no'} | {at} | {_f(r.get('moved'))}/{_f(r.get('n'))} | "
                     f"{_f(r.get('time_s'), 1)} | {_f(r.get('failures'))} | {_f(r.get('replans'))} | {plan} | "
                     f"{str(r.get('reason', '')).replace('|', '/')[:120]} |")
    return "\n".join(lines) + "\n"

"""Per-cell statistics of a multi-object planning study (Kim 2017 chapter 4, Figure 4.5, §4.5.2-4.5.4).

Why the optimality ratio is matched trial by trial: every algorithm plans the same instances (the
same shipped scenario, or the random instance of the same seed), so cost / exact cost on one instance
is the price of the algorithm's shortcuts there, without the instances' own spread. Planning times are
wall seconds on this machine (the dissertation's are Matlab + SMT on an i7 3.2 GHz); the costs, states
and ratios are deterministic, the times are not.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from typing import Any

from hil.study.spec import Study
from hil.study.summary import _f, _stats


def _instance_key(r: dict[str, Any]) -> tuple[str, str]:
    return (r.get("instance", ""), r.get("mode", ""))


def summarise_plan(study: Study, records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    exact = {_instance_key(r): r["cost"] for r in records
             if r.get("algorithm") == "exact" and r.get("finished") and r.get("cost") is not None}
    out = []
    for cell in study.cells:
        rs = [r for r in records if r["cell"] == cell.label]
        fin = [r for r in rs if r.get("finished")]
        algo = cell.params.get("algorithm")
        ratios = [r["cost"] / exact[_instance_key(r)] for r in fin
                  if _instance_key(r) in exact and exact[_instance_key(r)] > 0]
        ref = cell.reference
        out.append({
            "cell": cell.label, "algorithm": algo, "trials": len(rs), "finished": len(fin),
            "failed_trials": sum(1 for r in rs if not r.get("ok", True)),
            "time_limit_s": rs[0].get("time_limit_s") if rs else None,
            "n": rs[0].get("n") if rs else None, "m": rs[0].get("m") if rs else None,
            "time_s": _stats([r["time_s"] for r in fin]),
            "time_median_s": round(statistics.median(r["time_s"] for r in fin), 4) if fin else None,
            "expanded": _stats([float(r["expanded"]) for r in fin]),
            "expanded_median": statistics.median(r["expanded"] for r in fin) if fin else None,
            "cost": _stats([r["cost"] for r in fin]),
            "vs_exact": {"matched": len(ratios),
                         "median": round(statistics.median(ratios), 4) if ratios else None,
                         "max": round(max(ratios), 4) if ratios else None,
                         "optimal": sum(1 for q in ratios if q <= 1 + 1e-9)},
            "reference": {k.split("_", 1)[1]: v for k, v in ref.items() if k.startswith(f"{algo}_")},
        })
    return out


def markdown_plan(study: Study, cells: Sequence[dict[str, Any]]) -> str:
    lines = [f"# Study {study.name}", "", study.description, "",
             f"{study.trials} planning runs per cell (random instances: seeds {study.seed}..."
             f"{study.seed + study.trials - 1}; a shipped scenario is planned {study.trials} times). Time = wall "
             "seconds on this machine, median (max); finished = plans found within the cell's time limit "
             "(exact/basic have none before the optimum). cost / exact = median (max) over the instances "
             "where exact finished. The dissertation's figure (Matlab + SMT, i7 3.2 GHz) in [brackets].", "",
             "| cell | n | m | finished | time s | states expanded | cost m | cost / exact | optimal |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in cells:
        ref = c["reference"]
        tref = f" [{ref['time_s']:g}]" if "time_s" in ref else ""
        eref = f" [{ref['expanded']:.0f}]" if "expanded" in ref else ""
        t = "–" if c["time_median_s"] is None else f"{c['time_median_s']:.3f} ({c['time_s']['max']:.3f})"
        e = "–" if c["expanded_median"] is None else f"{c['expanded_median']:.0f}"
        over = c["trials"] - c["finished"]
        fin = f"{c['finished']}/{c['trials']}" + (f" ({over} > {c['time_limit_s']:g} s)" if over else "")
        v = c["vs_exact"]
        ratio = "–" if v["median"] is None else f"{v['median']:.3f} ({v['max']:.3f})"
        opt = "–" if not v["matched"] else f"{v['optimal']}/{v['matched']}"
        lines.append(f"| {c['cell']} | {_f(c['n'])} | {_f(c['m'])} | {fin} | {t}{tref} | {e}{eref} | "
                     f"{_f(c['cost']['mean'], 3)} | {ratio} | {opt} |")
    return "\n".join(lines) + "\n"

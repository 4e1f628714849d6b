"""Per-cell statistics of a primitive study (Kim 2017 §3.3.4, Table 3.1) beside the dissertation's.

Why x and the straight-line distance both: Table 3.1 lists mean (x, y, θ) ± σ per shape; issue 20's
fidelity criterion is the mean distance within 20 %, and for a strike that hooks sideways x alone
understates how far the object went. θ is in the model-file convention (sense · measured rotation,
calibration/README.md "Rotation convention"), as the dissertation lists it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from hil.study.spec import Study
from hil.study.summary import _f, _stats

FIDELITY_BAND = 0.20        # issue 20: mean distance within 20 % of the dissertation


def summarise_primitive(study: Study, records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for cell in study.cells:
        rs = [r for r in records if r["cell"] == cell.label]
        ok = [r for r in rs if r.get("success") and r.get("displacement")]
        ref = cell.reference
        row: dict[str, Any] = {
            "cell": cell.label, "primitive": cell.params.get("primitive"), "executor": cell.params.get("executor", "hil"),
            "shape": cell.params.get("shape"), "trials": len(rs), "measured": len(ok),
            "rejected": len(rs) - len(ok),
            "rejected_reasons": sorted({r.get("reason", "") for r in rs if r not in ok} - {""}),
            "x_cm": _stats([r["displacement"][0] for r in ok]),
            "y_cm": _stats([r["displacement"][1] for r in ok]),
            "theta_file_rad": _stats([r["theta_file"] for r in ok]),
            "distance_cm": _stats([r["distance"] for r in ok]),
            "truth_distance_cm": _stats([r["truth_distance"] for r in ok if r.get("truth_distance") is not None]),
            "reference": ref,
        }
        if "x_mean" in ref:
            ref_d = math.hypot(ref["x_mean"], ref.get("y_mean", 0.0))
            row["reference_distance_cm"] = round(ref_d, 2)
            for key, val in (("x_ratio", row["x_cm"]["mean"]), ("distance_ratio", row["distance_cm"]["mean"])):
                base = ref["x_mean"] if key == "x_ratio" else ref_d
                row[key] = None if val is None else round(val / base, 3)
            dr = row["distance_ratio"]
            if dr is not None:
                row["within_20pct"] = abs(dr - 1.0) <= FIDELITY_BAND
        out.append(row)
    return out


def _ms(s: dict[str, Any], nd: int = 1) -> str:
    return f"{_f(s['mean'], nd)} ± {_f(s['std'], nd)}"


def markdown_primitive(study: Study, cells: Sequence[dict[str, Any]]) -> str:
    """The Table 3.1 form: ours ± σ and the dissertation's [± σ] per cell, with the ratios."""
    lines = [f"# Study {study.name}", "", study.description, "",
             f"{study.trials} runs per cell (calibration seeds SeedSequence([{study.seed}, k])). Displacements in the "
             "primitive frame (object from (0, 0, 0), φ = 0), θ in the model-file convention (sense · measured "
             "rotation); the dissertation's figure in [brackets]. Distance = √(x² + y²) per run (the "
             "dissertation's from its mean x, y).", "",
             "| cell | runs ok | x cm | y cm | θ rad | distance cm | x ratio | distance ratio | within 20 % |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in cells:
        ref = c["reference"]

        def br(k: str, nd: int = 1, ref: dict[str, float] = ref) -> str:
            if f"{k}_mean" not in ref:
                return ""
            sd = f" ± {ref[f'{k}_std']:.{nd}f}" if f"{k}_std" in ref else ""
            return f" [{ref[f'{k}_mean']:.{nd}f}{sd}]"

        dref = f" [{c['reference_distance_cm']:.1f}]" if "reference_distance_cm" in c else ""
        within = "–" if "within_20pct" not in c else ("yes" if c["within_20pct"] else "no")
        lines.append(f"| {c['cell']} | {c['measured']}/{c['trials']} | {_ms(c['x_cm'])}{br('x')} | "
                     f"{_ms(c['y_cm'])}{br('y')} | {_ms(c['theta_file_rad'], 2)}{br('theta', 2)} | "
                     f"{_ms(c['distance_cm'])}{dref} | {_f(c.get('x_ratio'))} | {_f(c.get('distance_ratio'))} | "
                     f"{within} |")
    return "\n".join(lines) + "\n"

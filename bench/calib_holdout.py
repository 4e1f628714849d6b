"""Out-of-sample check of a loop-calibrated model against run files of another seed (issue 28, item 4).

    .venv/bin/python bench/calib_holdout.py calibration/models/hil.json RUNS.jsonl [RUNS.jsonl ...]

Per run file (one primitive each): the share of runs inside the model's 90 % region (Mahalanobis² of the
displacement ≤ χ²₃(0.9) = 6.25; U0: of the residual from d·per_d under noise_cov) and the planner's predicted
time of each run, `geometric_s` (Dubins u- + extra_init_length at nav speed, recorded by the loop) +
`Primitive.duration(d)`, against the measured dispatch → rest (calibration/README.md "Primitive time").
"""

from __future__ import annotations

import json
import sys

import numpy as np

from groundstation.planning.models import load_model

CHI2_3_90 = 6.2514


def check(model_path: str, runs_path: str) -> dict[str, object]:
    lines = [json.loads(x) for x in open(runs_path)]
    prim_name = lines[0]["header"]["primitive"]
    runs = [r for r in lines[1:] if r.get("ok", True) and r.get("displacement") is not None]
    entry = json.load(open(model_path))["primitives"][prim_name]
    sense = -1.0 if entry.get("rotation", "cw") == "cw" else 1.0
    x = np.array([r["displacement"] for r in runs], float)
    x[:, 2] *= sense
    if entry["kind"] == "analytic":
        d = np.array([r["extra"]["d_cm"] for r in runs], float)
        res = x - d[:, None] * np.asarray(entry["per_d"], float)[None, :]
        cov = np.asarray(entry["noise_cov"], float)
        param = d / 100.0
    else:
        res = x - np.asarray(entry["mean"], float)[None, :]
        cov = np.asarray(entry["cov"], float)
        param = np.zeros(len(runs))
    m2 = np.einsum("ni,ij,nj->n", res, np.linalg.pinv(cov), res)
    prim = load_model(model_path).primitive(prim_name)
    timed = [i for i, r in enumerate(runs) if "geometric_s" in r.get("extra", {}) and r.get("duration_s") is not None]
    out: dict[str, object] = {"primitive": prim_name, "runs": len(runs), "rejected": len(lines) - 1 - len(runs),
                              "inside_90": round(float(np.mean(m2 <= CHI2_3_90)), 3),
                              "mean": x.mean(0).round(2).tolist(), "sd": x.std(0, ddof=1).round(2).tolist()}
    if timed:
        pred = np.array([runs[i]["extra"]["geometric_s"] + float(prim.duration(np.array([param[i]]))[0])
                         for i in timed])
        meas = np.array([runs[i]["duration_s"] for i in timed])
        out.update(time_predicted_s=round(float(pred.mean()), 2), time_measured_s=round(float(meas.mean()), 2),
                   time_ratio=round(float(pred.mean() / meas.mean()), 3))
    return out


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    for path in argv[1:]:
        print(json.dumps({"runs_file": path, **check(argv[0], path)}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

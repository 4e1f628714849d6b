"""Bench: fit walls.WALL_LOSS on a HIL run's strikes that the wall slide model deflects.

    .venv/bin/tailbot sim paper_stuck_corner --no-camera --seed 1 --out RUN
    .venv/bin/python bench/wall_loss.py RUN/events.jsonl

For each dispatched strike whose nominal throw (paper.json's U2 mean, the dispatched phi) leaves the
arena, the loss k for which `walls.deflect` moves the object as far as the HIL did (from the strike's
`object_before` to the next dispatch's); prints k per strike and the median (docs/study.md).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

# bench/ holds other benchmarks named like our packages: keep it off the import path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from groundstation.planning import walls  # noqa: E402
from groundstation.planning.models import load_model  # noqa: E402

HALF = (2.59, 2.135)
R = 0.075


def slide(p: np.ndarray, q: np.ndarray, k: float) -> float:
    old = walls.WALL_LOSS
    walls.WALL_LOSS = k
    try:
        return float(np.hypot(*(walls.deflect(HALF, R, p[None], q[None])[0] - p)))
    finally:
        walls.WALL_LOSS = old


def main() -> None:
    prim = load_model("paper").primitive("U2")
    mu = prim.nominal(np.array([0.0]), -1)[0]
    events = [json.loads(line) for line in open(sys.argv[1], encoding="utf-8")]
    d = [e for e in events if e["kind"] == "dispatch" and "phi" in e]     # one per primitive run
    ks = []
    for a, b in zip(d[:-1], d[1:], strict=True):
        if a.get("primitive") != "U2":
            continue
        p = np.array(a["object_before"][:2])
        c, s = math.cos(a["phi"]), math.sin(a["phi"])
        q = p + np.array([c * mu[0] - s * mu[1], s * mu[0] + c * mu[1]])
        if np.allclose(walls.deflect(HALF, R, p[None], q[None])[0], q):
            continue                                   # not thrown into a wall
        moved = float(np.hypot(*(np.array(b["object_before"][:2]) - p)))
        lo, hi = 0.0, 5.0
        for _ in range(50):                            # the slide shrinks as the loss grows
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if slide(p, q, mid) > moved else (lo, mid)
        ks.append(0.5 * (lo + hi))
        print(f"| ({p[0]:.3f}, {p[1]:.3f}), {math.degrees(a['phi']):.0f}° | {moved:.3f} m | "
              f"{slide(p, q, 0.46):.3f} m | {ks[-1]:.2f} |")
    if ks:
        print(f"median loss {float(np.median(ks)):.2f} over {len(ks)} strikes")


if __name__ == "__main__":
    main()

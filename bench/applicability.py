"""Bench: which primitive applies where (groundstation/planning/applicability.py), as the Markdown table
of docs/study.md "strike_showcase".

    .venv/bin/python bench/applicability.py [--model paper]

Columns: the object in free space, 1.5 cm from a wall (Figure 3.22), in a corner 1.5 / 2 cm from two
walls (Figure 3.23), at paper_passage's start (Figure 3.21). Rows: each primitive in its measured sense
and mirrored (+). A cell gives how many of 360 push directions pass every check and their ranges
(arena frame, degrees), or the check that rules the last ones out. The car's own u- from where it stands is not part of the table (it
depends on the car's pose; the planner's error adds it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# bench/ holds other benchmarks named like our packages: keep it off the import path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from groundstation.planning import applicability as A  # noqa: E402
from groundstation.planning.geometry import Workspace  # noqa: E402
from groundstation.planning.models import load_model  # noqa: E402
from groundstation.planning.rrt import make_actions  # noqa: E402
from groundstation.scenario import Arena, load_scenario  # noqa: E402

NAMES = ("U0", "U1", "U2", "HOOK_TOW", "SNARE_DRAG", "HOOK_STRIKE")
HX, HY = 2.59, 2.135


def cell(r: A.Applicability) -> str:
    ws = r.windows()
    if r.ok.all():
        return "all"
    if ws:
        return f"{int(r.ok.sum())}: " + ", ".join(f"{lo:.0f}–{hi % 360:.0f}" for lo, hi in ws)
    return f"– ({r.blocker()})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="paper")
    args = ap.parse_args()
    model = load_model(args.model)
    actions = make_actions(model, NAMES, (-1, 1))
    free = Workspace.from_arena(Arena(size=(2 * HX, 2 * HY)))
    passage = load_scenario("paper_passage")
    rows = [("free space (0, 0)", free, (0.0, 0.0, 0.0)),
            ("1.5 cm from the top wall (Fig. 3.22)", free, (0.0, HY - 0.09, 0.0)),
            ("corner, 1.5 / 2 cm (Fig. 3.23)", free, (HX - 0.09, HY - 0.095, 0.0)),
            ("paper_passage start (Fig. 3.21)", Workspace.from_arena(passage.arena), passage.objects[0].pose)]
    res = [A.assess(ws, model, actions, obj) for _, ws, obj in rows]
    print("| primitive | " + " | ".join(name for name, _, _ in rows) + " |")
    print("| --- " * (len(rows) + 1) + "|")
    for i, a in enumerate(actions):
        print(f"| {a.label} | " + " | ".join(cell(r[i]) for r in res) + " |")


if __name__ == "__main__":
    main()

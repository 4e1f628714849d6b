"""docs/study.md "random_multi" table from a `tailbot study random_multi` output folder.

    python3 docs/study/random_multi/why.py [STUDY_DIR] [-v]

Per trial (its run folder's events.jsonl; `poses` = physics truth without the camera): whether the
formula held, objects per goal at the end, sim time, failed scripts / replans (and the replans that found
no plan), segment TIMEOUTs, and how many objects stayed >= 3 s inside a goal circle and then left it
(pushed or dragged out; -v lists each with the nearest car and its distance at that moment)."""

import json
import math
import sys
from pathlib import Path


def main() -> None:
    args = [a for a in sys.argv[1:] if not a.startswith("-")]
    study = Path(args[0] if args else "/work/out-33/random")
    rows = sorted((json.loads(line) for line in open(study / "trials.jsonl")), key=lambda r: r["trial"])
    for r in rows:
        ev = [json.loads(line) for line in open(Path(r["out_dir"]) / "events.jsonl")]
        sc = next(e for e in ev if e["kind"] == "scene")
        goals = {g["id"]: (g["position"], g["radius"]) for g in sc["goals"]}
        cars = [c["id"] for c in sc["cars"]]
        poses = [e for e in ev if e["kind"] == "poses"]
        out = []
        for o in sc["objects"]:
            inside = None
            for e in poses:
                p = e["entities"].get(o["id"])
                if p is None:
                    continue
                g = next((gid for gid, (c, rad) in goals.items() if math.dist(p[:2], c) <= rad), None)
                if g and not inside:
                    inside = (g, e["t"])
                elif inside and g is None and e["t"] - inside[1] < 3.0:
                    inside = None                    # towed through a goal on its way, not delivered there
                elif inside and g is None:
                    near = min(cars, key=lambda c: math.dist(e["entities"][c][:2], p[:2]))
                    out.append((o["id"], inside[0], round(e["t"]), near,
                                round(math.dist(e["entities"][near][:2], p[:2]), 2)))
                    inside = None
        failed_replans = sum(1 for e in ev if e["kind"] == "replan_failed")
        timeouts = sum(1 for e in ev if e["kind"] == "fault" and e.get("code") == 1)
        at = ", ".join(f"{g} {k}" for g, k in r["at_goals"].items())
        reason = r["reason"].replace("plan finished but the formula does not hold", "plan ended, formula false")
        reason = reason.replace(" (drive it inside by hand, then run again)", "")
        print(f"| {r['trial'] + 1} | {r['instance']} | {'yes' if r['success'] else 'NO'} | {at} | {r['time_s']:.0f} | "
              f"{r['failures']} / {r['replans']} ({failed_replans} failed) | {timeouts} | {len(out)} | {reason} |")
        if "-v" in sys.argv and out:
            print("    left a goal (object, goal, t s, nearest car, m):", out)


if __name__ == "__main__":
    main()

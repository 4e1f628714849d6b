"""docs/study.md: for each object that stayed >= 3 s in a goal and then left it, the nearest car, its script
label and segment (the phase: a tow LINE, the unhook ARC, ...), and a tally by phase.

    python3 docs/study/random_multi/exits.py STUDY_DIR
"""
import collections
import json
import math
import sys
from pathlib import Path

study = Path(sys.argv[1])
rows = sorted((json.loads(line) for line in open(study / "trials.jsonl")), key=lambda r: r["trial"])
tally = collections.Counter()
for r in rows:
    ev = [json.loads(line) for line in open(Path(r["out_dir"]) / "events.jsonl")]
    sc = next(e for e in ev if e["kind"] == "scene")
    goals = {g["id"]: (g["position"], g["radius"]) for g in sc["goals"]}
    cars = [c["id"] for c in sc["cars"]]
    seg = {c: ("-", "-") for c in cars}
    label = {c: "-" for c in cars}
    inside = {}
    out = []
    for e in ev:
        k = e["kind"]
        if k == "dispatch" and "car" in e:
            label[e["car"]] = e["label"] + f"#{e['script_id']}/{e['segments']}"
        elif k == "statustext" and e["text"].startswith("seg "):
            seg[e["car"]] = (e["text"].split()[1], e["text"].split()[2])
        elif k == "statustext" and (" done" in e["text"] or "failed" in e["text"]):
            seg[e["car"]] = ("idle", e["text"][:20])
        elif k == "poses":
            for o in sc["objects"]:
                p = e["entities"].get(o["id"])
                if p is None:
                    continue
                g = next((gid for gid, (c, rad) in goals.items() if math.dist(p[:2], c) <= rad), None)
                st = inside.get(o["id"])
                if g and not st:
                    inside[o["id"]] = (g, e["t"])
                elif st and g is None and e["t"] - st[1] < 3.0:
                    inside[o["id"]] = None
                elif st and g is None:
                    near = min(cars, key=lambda c: math.dist(e["entities"][c][:2], p[:2]))
                    d = math.dist(e["entities"][near][:2], p[:2])
                    out.append((o["id"], st[0], e["t"], near, round(d, 2), label[near], seg[near]))
                    tally[(label[near].split("#")[0], label[near].split("/")[-1], seg[near][0], seg[near][1])] += 1
                    inside[o["id"]] = None
    print(f"trial {r['trial']+1} {r['instance']} ok={r['success']} at={r['at_goals']} reason={r['reason'][:60]}")
    for x in out:
        print("   ", x)
print("by phase:", tally.most_common())

"""Bench: what one primitive really does to the object from a given spot (physics world, in-process firmware).

    .venv/bin/python bench/strike_probe.py SCENARIO [--primitive U2] [--phi DEG ...] [--sense -1 1]
        [--seeds 3] [--object X Y TH] [--robot X Y H]

Why: the executive's re-aim rule and the planner's passage strikes need to know which push directions
and senses move an object pressed into a corner or aimed through a gap in the `lab` HIL, not in the
model. Each run builds the scenario's world (its walls, obstacles and `[hil.physics]` profile, default
`lab`), puts the object and car where asked, compiles the step as the executive does (planner
`describe` -> `executive.compile_motion`: the Dubins u- with the executive's clearance) and ticks the
firmware's executor in-process with truth pose fixes (hil/inproc.py; no radio, no camera). Prints the
model's predicted landing point (wall slide included) and where the object stopped, per run.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def probe(sc_name: str, prim_name: str, phi: float, sense: int, seed: int, obj=None, robot=None,
          no_obstacles: bool = False) -> dict:
    from groundstation.executive import compile_motion
    from groundstation.fleet.scripts import CarLimits
    from groundstation.planning import walls
    from groundstation.planning.geometry import Workspace
    from groundstation.planning.models import load_model
    from groundstation.planning.motion import describe
    from groundstation.scenario import load_scenario
    from hil.inproc import InProcessCar
    from hil.world import World

    sc = load_scenario(sc_name)
    o = sc.objects[0]
    r = sc.robots[0]
    if obj is not None:
        o = replace(o, pose=tuple(obj))
    if robot is not None:
        r = replace(r, pose=tuple(robot))
    sc = replace(sc, objects=(o, *sc.objects[1:]), robots=(r, *sc.robots[1:]))
    if no_obstacles:                       # the same strike in the open: what the walls take from it
        sc = replace(sc, arena=replace(sc.arena, obstacles=()))
    model = load_model(sc.planner.model, tail_length=r.tail.length, object_radius=o.size)
    prim = model.primitive(prim_name)
    before = np.asarray(o.pose, float)
    mu = prim.nominal(np.array([0.0]), sense)[0]
    c, s = math.cos(phi), math.sin(phi)
    after = np.array([before[0] + c * mu[0] - s * mu[1], before[1] + s * mu[0] + c * mu[1], before[2] + mu[2]])
    if prim.motion in walls.THROWN:
        ws = Workspace.from_arena(sc.arena)
        after = walls.deflect(ws.half, model.object_radius, before[None], after[None])[0]
    rm = describe(prim, tuple(before), phi, sense, 0.0, model, tuple(after))
    w = World.from_scenario(sc, seed)
    rng = np.random.default_rng(seed)
    w.bend_tail(r.id, rng, 0.12)
    comp = compile_motion(sc, rm, r.pose, tuple(before), 1, CarLimits(turning_radius=model.robot.turning_radius),
                          -1)
    car = InProcessCar(w, r.id, target=o.id)
    # the chain's contact with a block before the object first moves (the strike's sweep, not the u-)
    ws = Workspace.from_arena(sc.arena)
    seen = {"hit_t": None, "touch_before": 0, "touch_after": 0, "n": 0}
    tick = car.tick

    def watched() -> None:
        tick()
        seen["n"] += 1
        if seen["n"] % 2:
            return
        vx, vy, _ = w.velocities()[o.id]
        cx, cy, ch = w.poses()[r.id]
        rv = w.velocities()[r.id]
        if seen.get("fast_h") is None and math.hypot(rv[0], rv[1]) > 1.2:
            seen["fast_h"], seen["h"] = ch, ch
        if seen.get("h") is not None and seen["hit_t"] is None:
            seen["turn"] = seen.get("turn", 0.0) + ((ch - seen["h"] + math.pi) % (2 * math.pi) - math.pi)
            seen["h"] = ch
        if seen["hit_t"] is None and math.hypot(vx, vy) > 0.05:
            seen["hit_t"] = car.now
        pts = np.asarray(w.chain(r.id), float)
        touch = ws.has_obstacles and (~ws.points_free(pts, 0.02, walls=False)).any()
        key = "touch_before" if seen["hit_t"] is None else "touch_after"
        seen[key] += int(touch)

    car.tick = watched
    res = car.run(comp.script, max_time=60.0)
    t_stop = car.now + 4.0
    while car.now < t_stop:
        car.tick()
        vx, vy, om = w.velocities()[o.id]
        if math.hypot(vx, vy) < 0.005 and abs(om) < 0.02:
            break
    ox, oy, _ = w.poses()[o.id]
    return {"state": res.state, "segment": res.segment, "predicted": (float(after[0]), float(after[1])),
            "final": (ox, oy), "moved": math.hypot(ox - before[0], oy - before[1]),
            "predicted_moved": float(math.hypot(after[0] - before[0], after[1] - before[1])),
            "chain_on_block_before_hit_s": seen["touch_before"] * 2 * car.dt,
            "chain_on_block_after_hit_s": seen["touch_after"] * 2 * car.dt,
            "turn_before_hit_deg": math.degrees(seen.get("turn", float("nan")))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--primitive", default="U2")
    ap.add_argument("--phi", type=float, nargs="+", required=True, help="push directions, degrees")
    ap.add_argument("--sense", type=int, nargs="+", default=[-1])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--object", type=float, nargs=3)
    ap.add_argument("--robot", type=float, nargs=3)
    ap.add_argument("--no-obstacles", action="store_true", help="the scenario's arena without its blocks")
    a = ap.parse_args()
    for sense in a.sense:
        for deg in a.phi:
            for seed in range(1, a.seeds + 1):
                r = probe(a.scenario, a.primitive, math.radians(deg), sense, seed, a.object, a.robot, a.no_obstacles)
                print(f"{a.primitive} sense {sense:+d} phi {deg:6.1f} seed {seed}: {r['state']:7s} seg {r['segment']}"
                      f" moved {r['moved']:.3f} m (model {r['predicted_moved']:.3f}) final ({r['final'][0]:.3f}, "
                      f"{r['final'][1]:.3f}) predicted ({r['predicted'][0]:.3f}, {r['predicted'][1]:.3f}); chain on a block "
                      f"{r['chain_on_block_before_hit_s']:.2f} s before the hit, {r['chain_on_block_after_hit_s']:.2f} s after; car turned {r['turn_before_hit_deg']:.0f}° at speed "
                      "before the hit",
                      flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

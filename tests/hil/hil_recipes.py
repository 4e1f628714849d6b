"""Scripted car motions for the physics must-shows (open loop: speed, steer, duration).

The car is a stiff velocity servo at these loads, so open-loop arcs and lines are accurate
enough; the fleet engineer compiles the same geometry into LINE / ARC / STRIKE segments.
"""

from __future__ import annotations

import math

from groundstation.scenario import Scenario, parse_scenario
from hil.world import World

Move = tuple  # (speed m/s, steer rad | Hold, seconds, hook)


class Hold:
    """Steer to hold a heading (a tiny P controller, like the firmware's line follower)."""

    def __init__(self, heading: float, gain: float = 3.0):
        self.heading, self.gain = heading, gain

    def __call__(self, world: World, rid: str) -> float:
        th = world.poses()[rid][2]
        err = math.atan2(math.sin(self.heading - th), math.cos(self.heading - th))
        return self.gain * err


def scenario(robots: list[tuple[str, tuple[float, float, float]]],
             objects: list[tuple[str, tuple[float, float, float], str]],
             size: tuple[float, float] = (5.0, 4.0), physics: dict | None = None) -> Scenario:
    """A small arena scenario built from TOML text (the same loader users run)."""
    lines = ["schema = 1", 'name = "hil-test"', "[arena]", f"size = [{size[0]}, {size[1]}]"]
    if physics:
        lines.append("[hil.physics]")
        lines.extend(f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {v}" for k, v in physics.items())
    for rid, pose in robots:
        lines += ["[[robots]]", f'id = "{rid}"', f"pose = [{pose[0]}, {pose[1]}, {pose[2]}]"]
    for oid, pose, shape in objects:
        lines += ["[[objects]]", f'id = "{oid}"', f"pose = [{pose[0]}, {pose[1]}, {pose[2]}]",
                  f'shape = "{shape}"']
    lines += ["[[goals]]", 'id = "g1"', "position = [0.0, 0.0]", "[task]", 'kind = "multi"',
              'formula = "forall o. AT(o, g1)"']
    return parse_scenario("\n".join(lines))


def run(world: World, moves: dict[str, list[Move]], settle: float = 1.5, dt: float = 0.01) -> None:
    """Play each robot's move list in parallel, then stop every car and let things settle."""
    def steer(rid: str, st) -> float:
        return st(world, rid) if callable(st) else st

    idx = {rid: 0 for rid in moves}
    left = {rid: (ms[0][2] if ms else 0.0) for rid, ms in moves.items()}
    for rid, ms in moves.items():
        if ms:
            world.set_command(rid, ms[0][0], steer(rid, ms[0][1]), ms[0][3])
    while any(idx[r] < len(moves[r]) for r in moves):
        world.step(dt)
        for rid, ms in moves.items():
            if idx[rid] >= len(ms):
                continue
            if callable(ms[idx[rid]][1]):
                world.set_command(rid, ms[idx[rid]][0], steer(rid, ms[idx[rid]][1]), ms[idx[rid]][3])
            left[rid] -= dt
            if left[rid] <= 1e-9:
                idx[rid] += 1
                if idx[rid] < len(ms):
                    s, st, d, hk = ms[idx[rid]]
                    left[rid] = d
                    world.set_command(rid, s, steer(rid, st), hk)
                else:
                    world.set_command(rid, 0.0, 0.0, ms[-1][3])
    t_end = world.time + settle
    while world.time < t_end - 1e-9:
        world.step(dt)


def arc_time(world: World, sweep: float, speed: float) -> float:
    """Seconds to sweep `sweep` rad at steering lock and `speed`."""
    return abs(sweep) * world.params.turn_radius / abs(speed)


def dist_time(d: float, speed: float) -> float:
    return abs(d / speed)

"""An object struck into an arena wall slides along it (Kim 2017 §3.7.3, Figure 3.23).

Why: in a corner the strike's lock circle fits only with its centre towards the arena's middle, so the
strike throws the object at about 45° into one of the walls (applicability.py); the wall takes the
normal part of its velocity and it slides away along the wall, out of the corner. Without this the
planner treats such a throw as a collision and finds no first move at all.

Model (free sliding under constant floor friction: the distance still to go is proportional to the
speed squared): the object runs along the nominal chord until its disc touches the wall; the impact
removes the normal velocity and `WALL_LOSS` times the normal speed from the tangential one; the rest
of the travel is then scaled by (tangential speed after / speed before)^2 along the wall, stopping at
the next wall. Only the arena's walls are modelled (static obstacles are rejected as collisions, as
before), and only thrown objects (strikes): a dragged object is held by the chain.

WALL_LOSS: Coulomb friction during the impulse with the HIL's surface values (hil/params.py:
object-wall friction 0.8 x 0.5, restitution 0.5 x 0.3) would give 0.4 x 1.15 = 0.46, which predicted
slides 2-6 x longer than the HIL's (the spinning object and the chain also touch the wall); fitted
instead on the 5 wall-deflected strikes of `tailbot sim paper_stuck_corner --no-camera --seed 1`
(k per strike 0.65-1.38, median 1.13; docs/study.md "strike showcase"). A lab's walls need their own.
"""

from __future__ import annotations

import numpy as np

WALL_LOSS = 1.13
THROWN = ("strike", "hook_strike")
_EPS = 0.002    # m: a deflected object stops this far inside the wall's contact line


def deflect(half: tuple[float, float], radius: float, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """`after` (..., >= 2; x, y first) with the objects whose chord leaves the arena slid along the wall
    they hit; other columns (theta) and objects that stay inside are unchanged."""
    after = np.array(after, float, copy=True)
    p, q = np.asarray(before, float)[..., :2], after[..., :2]
    # the box the centre may occupy, widened to hold a start that is already closer than _EPS
    bx = np.maximum(half[0] - radius - _EPS, np.abs(p[..., 0]))
    by = np.maximum(half[1] - radius - _EPS, np.abs(p[..., 1]))
    out = (np.abs(q[..., 0]) > bx) | (np.abs(q[..., 1]) > by)
    if not out.any():
        return after
    p, q, bx, by = p[out], q[out], bx[out], by[out]
    d = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(d[:, 0] > 0, (bx - p[:, 0]) / d[:, 0], np.where(d[:, 0] < 0, (-bx - p[:, 0]) / d[:, 0], np.inf))
        ty = np.where(d[:, 1] > 0, (by - p[:, 1]) / d[:, 1], np.where(d[:, 1] < 0, (-by - p[:, 1]) / d[:, 1], np.inf))
    t = np.clip(np.minimum(tx, ty), 0.0, 1.0)
    contact = p + t[:, None] * d
    length = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    hit_x = tx <= ty                               # the wall hit is normal to x (else to y)
    normal = np.where(hit_x, np.abs(d[:, 0]), np.abs(d[:, 1])) / length
    tang = np.where(hit_x, d[:, 1], d[:, 0]) / length      # signed, along the wall
    keep = np.maximum(np.abs(tang) - WALL_LOSS * normal, 0.0)
    slide = (1.0 - t) * length * keep ** 2 * np.sign(tang)
    new = contact.copy()
    new[:, 1] += np.where(hit_x, slide, 0.0)
    new[:, 0] += np.where(hit_x, 0.0, slide)
    new[:, 0] = np.clip(new[:, 0], -bx, bx)         # the slide stops at the next wall (a corner)
    new[:, 1] = np.clip(new[:, 1], -by, by)
    sub = after[out]
    sub[:, :2] = new
    after[out] = sub
    return after


def aim_point(half: tuple[float, float], radius: float, motion: str, before, phi: float, disp, after) -> np.ndarray:
    """Where the adjustable planner should aim a planned step's mean displacement (x, y): the step's
    `after` itself, or for a throw the wall deflected there, the undeflected end it was thrown at.

    Why: re-aiming a deflected strike straight at its landing point would turn it along the wall
    and put the lock circle into the other wall of a corner."""
    before = np.asarray(before, float)
    c, s = np.cos(phi), np.sin(phi)
    free = before[:2] + np.array([c * disp[0] - s * disp[1], s * disp[0] + c * disp[1]])
    if motion in THROWN:
        landed = deflect(half, radius, before[None, :2], free[None])[0]
        if not np.allclose(landed, free) and np.allclose(landed, np.asarray(after, float)[:2], atol=1e-6):
            return free
    return np.asarray(after, float)[:2]

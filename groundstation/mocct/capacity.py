"""Towing capacities C1 (one robot) and C2 (a conjoined pair) as predicates over object sets.

`count`: the dissertation's experiments (|O_p| <= C̄1, |O_p| <= C̄2).  `mass`: the practitioner's
guideline of §4.6.3, eqs 4.13-4.16 — the robots' pull must beat tail plus object friction, and
the tail(s) must be long enough to wrap the load plus the robots' extent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

G = 9.81
MU_OBJECT = 0.6655  # object-floor friction (dissertation, chapter 3)
MU_TAIL = 0.5952  # tail-floor friction
MU_DRIVE = 0.6  # assumed wheel-floor traction of a 0.7 kg car (not given in the dissertation)


@dataclass(frozen=True)
class TailCheck:
    """Result of the eqs 4.13-4.16 guideline for one robot or a pair."""

    ok: bool
    pull: float  # F_r, N
    tail_friction: float  # F_t, N
    object_friction: float  # F_o, N
    length: float  # tail length available, m
    length_needed: float  # max(d_o + d_r, 2πκ), m
    reason: str


def tail_guideline(
    tail_lengths: tuple[float, ...],
    tail_masses: tuple[float, ...],
    robot_masses: tuple[float, ...],
    load_mass: float,
    load_perimeter: float,
    robot_extent: float = 0.20,
    kappas: tuple[float, ...] | None = None,
    mu_tail: float = MU_TAIL,
    mu_object: float = MU_OBJECT,
    mu_drive: float = MU_DRIVE,
) -> TailCheck:
    """Eqs 4.13-4.16 for one robot (1-tuples) or a conjoined pair (2-tuples).

    4.13: F_r >= F_t + F_o with F_t = μ_t m_t L g (all tails) and F_o = μ_o M_o g.  With unequal
    robots the pair pulls at twice the weaker robot's force (§4.6.3).  4.14: L >= d_o + d_r (d_r per
    robot).  4.15/4.16: L >= 2π Σ ω_i κ_i with ω_i the tail-length ratios.
    """
    k = len(tail_lengths)
    if k not in (1, 2) or len(tail_masses) != k or len(robot_masses) != k:
        raise ValueError("give one value per robot, for one robot or a pair")
    pulls = [mu_drive * m * G for m in robot_masses]
    pull = k * min(pulls)
    f_t = sum(mu_tail * m_tail * G for m_tail in tail_masses)  # m_t·L is the tail's mass
    f_o = mu_object * load_mass * G
    length = sum(tail_lengths)
    kap = kappas or tuple(0.0 for _ in tail_lengths)
    omega = [lt / length for lt in tail_lengths]
    bend = 2 * math.pi * sum(w * c for w, c in zip(omega, kap, strict=True))
    need = max(load_perimeter + k * robot_extent, bend)
    reasons = []
    if pull < f_t + f_o:
        reasons.append(f"pull {pull:.2f} N < tail {f_t:.2f} N + load {f_o:.2f} N friction (eq 4.13)")
    if length < need:
        reasons.append(f"tail {length:.2f} m < {need:.2f} m needed to wrap the load (eqs 4.14-4.16)")
    return TailCheck(not reasons, pull, f_t, f_o, length, need, "; ".join(reasons) or "ok")


def bundle_perimeter(radii: list[float], hull_perimeter: float = 0.0) -> float:
    """Boundary length a tail must wrap: hull of the sites plus one object circumference.

    Objects in one bundle are assumed packed in a disc (packing density 0.8).  d_r (robot extent)
    defaults to 0.20 m, our car's width plus hook clearance (an assumption; not in the dissertation)."""
    if not radii:
        return 0.0
    packed = math.sqrt(sum(r * r for r in radii) / 0.8) if len(radii) > 1 else radii[0]
    return hull_perimeter + 2 * math.pi * max(packed, max(radii))

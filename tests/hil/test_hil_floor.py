"""Floor contact of the HIL world: seeded floor-friction variation and the objects' shell mass model
(hil/params.py `floor_mu_run_sd`, `floor_mu_body_sd`, `object_shell`)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hil_recipes import scenario

from groundstation.errors import BadInput
from hil.params import PhysicsParams
from hil.world import World, wall_radii


def _world(seed: int, shape: str = "cylinder", **phys) -> World:
    sc = scenario([("r1", (-0.6, -0.23, 0.0))], [("o1", (0.0, 0.0, 0.0), shape)])
    return World.from_scenario(sc, seed=seed, params=replace(PhysicsParams(), **phys))


def _floor_mu(w: World) -> np.ndarray:
    """μ of every floor-friction pivot (max_force / (m g)): links first, then the object."""
    g = w.params.g
    bodies = w.cars["r1"].links + [w.objects["o1"]]
    out = []
    for b in bodies:
        pj = [c for c in w.space.constraints if c.a is w.space.static_body and c.b is b and c.__class__.__name__
              == "PivotJoint"]
        assert len(pj) == 1
        out.append(pj[0].max_force / (b.mass * g))
    return np.array(out)


def test_floor_friction_variation_is_seeded_reproducible_and_off_when_zero():
    var = {"floor_mu_run_sd": 0.05, "floor_mu_body_sd": 0.10}
    a, b, c = _floor_mu(_world(7, **var)), _floor_mu(_world(7, **var)), _floor_mu(_world(8, **var))
    assert np.array_equal(a, b)                           # same seed: the same floor
    assert not np.allclose(a, c)                          # another seed: another floor
    p = PhysicsParams()
    nominal = np.array([p.mu_tail] * (len(a) - 1) + [p.mu_object])
    rel = a / nominal - 1
    assert 0 < np.abs(rel).max() <= 3 * (0.05 + 0.10) + 1e-12
    flat = _floor_mu(_world(7))                            # the default is a uniform floor: exactly the
    assert p.floor_mu_run_sd == p.floor_mu_body_sd == 0.0  # dissertation's μ on every body
    assert np.allclose(flat, nominal, rtol=0, atol=1e-12)


def test_floor_variation_spread_matches_its_parameters():
    """Over many worlds the links' relative μ spread is sqrt(run² + body²), the per-run part shared."""
    rels, means = [], []
    for s in range(60):
        mu = _floor_mu(_world(s, floor_mu_run_sd=0.05, floor_mu_body_sd=0.10))[:-1] / PhysicsParams().mu_tail - 1
        rels.extend(mu)
        means.append(mu.mean())
    assert np.std(rels) == pytest.approx(math.hypot(0.05, 0.10), rel=0.15)
    # the mean over 18 links keeps the shared part: sqrt(0.05² + 0.10²/18)
    assert np.std(means) == pytest.approx(math.hypot(0.05, 0.10 / math.sqrt(18)), rel=0.3)


def test_floor_variation_does_not_shift_the_sensor_noise_stream():
    w0 = _world(5, floor_mu_run_sd=0.0, floor_mu_body_sd=0.0)
    w1 = _world(5, floor_mu_run_sd=0.1, floor_mu_body_sd=0.1)
    assert w0.rng.standard_normal() == w1.rng.standard_normal()


@pytest.mark.parametrize("key, value", [("floor_mu_body_sd", 0.5), ("floor_mu_run_sd", -0.1), ("object_shell", 1.5)])
def test_floor_parameters_out_of_range_are_rejected_with_the_fix(key, value):
    with pytest.raises(BadInput, match=key):
        PhysicsParams.from_table({key: value})


def test_wall_radii_of_outlines():
    r = 0.075
    assert wall_radii("cylinder", r) == pytest.approx((r, r), rel=1e-3)
    # a square wall of circumradius R (side a = R√2): RMS² = a²/4 + a²/12 = a²/3
    assert wall_radii("square", r)[1] == pytest.approx(math.sqrt(2 * r * r / 3), rel=1e-3)
    for shape in ("triangle", "square", "star"):
        mean, rms = wall_radii(shape, r)
        assert 0.4 * r < mean < rms < r


@pytest.mark.parametrize("shape", ["cylinder", "square", "triangle", "star"])
def test_shell_objects_blend_plate_and_wall_inertia_and_torque(shape):
    """object_shell 0 keeps pymunk's plate moment (the old world); 1 puts the mass on the outline; the
    floor-friction torque limit is μ·m·g·r_g either way."""
    pw = _world(1, shape, object_shell=0.0)
    plate_moment = float(pw.objects["o1"].moment)        # pymunk's, from the shapes
    for shell in (0.3, 1.0):
        w = _world(1, shape, object_shell=shell)
        b = w.objects["o1"]
        _, rms = wall_radii(shape, 0.075)
        assert b.moment == pytest.approx((1 - shell) * plate_moment + shell * b.mass * rms ** 2)
        assert b.moment > plate_moment
        joints = {c.__class__.__name__: c for c in w.space.constraints if c.a is w.space.static_body and c.b is b}
        assert joints["GearJoint"].max_force == pytest.approx(joints["PivotJoint"].max_force
                                                               * math.sqrt(b.moment / b.mass))


def test_shell_zero_is_the_solid_plate_of_the_original_world():
    b = _world(3, object_shell=0.0).objects["o1"]
    assert b.moment == 0.5 * b.mass * 0.075 ** 2           # pymunk's disc moment, untouched
    assert 0 < PhysicsParams().object_shell < 1            # the default: part shell (hil/params.py)

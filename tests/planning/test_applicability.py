"""Applicability near walls and obstacles (applicability.py), the wall slide of a thrown object (walls.py)
and the dense car-path / chain checks (sweep.py): Kim 2017 §3.7.3, Figures 3.21-3.23."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.errors import BadInput
from groundstation.planning import applicability as A
from groundstation.planning import dubins, sweep, walls
from groundstation.planning.geometry import Workspace
from groundstation.planning.models import load_model
from groundstation.planning.planner import Planner
from groundstation.planning.rrt import make_actions
from groundstation.scenario import Arena, Obstacle, load_scenario

ARENA = Arena(size=(5.18, 4.27))
HX, HY = 2.59, 2.135
ALL = ("U0", "U1", "U2", "HOOK_TOW", "SNARE_DRAG", "HOOK_STRIKE")
DRAGS_AND_WINDS = ("U0", "U1", "HOOK_TOW", "SNARE_DRAG")


@pytest.fixture(scope="module")
def model():
    return load_model("paper")


def _assess(model, obj, arena=ARENA, names=ALL, robot=None):
    ws = Workspace.from_arena(arena)
    res = A.assess(ws, model, make_actions(model, names), obj, robot)
    return {r.label: r for r in res}


def _in(windows, deg):
    return any(lo <= deg <= hi or lo <= deg + 360 <= hi for lo, hi in windows)


def test_in_free_space_every_primitive_applies(model):
    # free space = no wall within any primitive's footprint: the strike's approach pose lies
    # strike_reach + strike_lead_in (1.64 m) plus the circle beside the object, more than the
    # paper arena's 2.135 m half height allows in every direction
    res = _assess(model, (0.0, 0.0, 0.0), arena=Arena(size=(8.0, 8.0)))
    for name in ALL:
        assert res[name].ok.all(), res[name].describe()


def test_at_a_wall_only_the_strikes_apply_with_the_lock_circle_beside_the_wall(model):
    """Figure 3.22: 1.5 cm from the top wall no wrap or wind circle fits; the strike whips along the wall
    with its lock circle on the arena side, or glances off it, never straight away from it."""
    obj = (0.0, HY - 0.075 - 0.015, 0.0)
    res = _assess(model, obj)
    for name in DRAGS_AND_WINDS:
        assert not res[name].ok.any()
        assert res[name].blocker() == "car path", res[name].describe()     # the circle round it crosses the wall
    u2 = res["U2"]
    assert _in(u2.windows(), 0.0)                  # along the wall, the wall on the strike's left (cw)
    assert not _in(u2.windows(), 180.0)            # the other way the lock circle would be in the wall
    assert not _in(u2.windows(), 120.0)            # a throw back along it: the run-up would be in the wall
    c = sweep.strike_centre(model.primitive("U2"), np.array([obj]), u2.phi[u2.ok], np.full(u2.ok.sum(), -1))
    assert np.all(c[:, 1] < obj[1] - 0.25)        # every admitted lock circle lies beside it, on the arena side


def test_in_a_corner_only_the_diagonal_strike_applies(model):
    """Figure 3.23: 1.5 / 2 cm from two walls only a lock circle towards the arena's middle fits; it
    throws the object about 45° into a wall, which it slides along (walls.py)."""
    obj = (HX - 0.09, HY - 0.095, 0.0)
    res = _assess(model, obj)
    u2 = res["U2"]
    assert u2.ok.any()
    # the strike is aimed (strike_aim 30°): its layout lies 30° clockwise of the throw, so the lock
    # circle towards the arena's middle throws the object down the right wall or into it, out of the corner
    assert all(255 <= lo and hi <= 315 for lo, hi in u2.windows()), u2.windows()
    c = sweep.strike_centre(model.primitive("U2"), np.array([obj]), u2.phi[u2.ok], np.full(u2.ok.sum(), -1))
    assert np.all((c[:, 0] < obj[0] - 0.25) & (c[:, 1] < obj[1] - 0.25))
    for name in DRAGS_AND_WINDS:
        assert not res[name].ok.any(), res[name].describe()
    # every admitted direction throws the object away from the top wall; the steeper ones into the right
    # wall, which it slides along (walls.py)
    thrown = u2.phi[u2.ok]
    assert np.all(np.sin(thrown) < -0.7)
    free = np.asarray(obj)[None, :2] + np.column_stack([np.cos(thrown), np.sin(thrown)]) * 0.8
    assert np.any(free[:, 0] > HX - 0.075)


def test_the_chain_cannot_strike_through_a_wall(model):
    """An object beyond a thin wall, the lock circle on this side: the car path fits but the chain's sweep
    does not (the tree used to accept such a strike across the passage's wall)."""
    wall = Arena(size=(5.18, 4.27), obstacles=(Obstacle(((0.5, -2.135), (0.54, -2.135), (0.54, 2.135),
                                                          (0.5, 2.135))),))
    ws = Workspace.from_arena(wall)
    prim = model.primitive("U2")
    obj = np.array([[0.70, 0.0]])
    phi = np.array([-math.pi / 2])                 # heading -y; cw: the lock circle to its right (-x)
    reach, aim = prim.geometry["strike_reach"], prim.geometry["strike_aim"]     # the layout aimed 30° cw
    assert sweep.strike_centre(prim, obj, phi, np.array([-1]))[0] == pytest.approx(
        [0.70 - reach * math.cos(aim), -reach * math.sin(aim)])
    assert not sweep.chain_free(ws, prim, obj, phi, np.array([-1]))[0]
    assert sweep.chain_free(ws, prim, obj, phi, np.array([1]))[0]   # the mirror sense strikes from the far side
    assert sweep.chain_free(Workspace.from_arena(ARENA), prim, obj, phi, np.array([-1]))[0]


def test_a_dubins_path_cannot_jump_a_thin_wall_between_samples(model):
    """The mechanism behind "the car stays where it fits": 10 poses on a 4 m path are 0.44 m apart, so
    a 4 cm wall (or a gap narrower than the car) can fall between two of them."""
    wall = Arena(size=(5.18, 4.27), obstacles=(Obstacle(((0.5, -2.135), (0.54, -2.135), (0.54, 0.35), (0.5, 0.35))),
                                              Obstacle(((0.5, 0.65), (0.54, 0.65), (0.54, 2.135), (0.5, 2.135)))))
    ws = Workspace.from_arena(wall)
    rb, rm = model.robot.body_radius, 0.10
    # 4.5 m straight: the 10 poses are 0.5 m apart, at x = 0.27 and 0.77, both 0.23 m from the wall's faces
    through_wall = dubins.shortest(np.array([[-2.23, -1.0, 0.0]]), np.array([[2.27, -1.0, 0.0]]), 0.3)
    old = ws.points_free(dubins.sample_poses(through_wall, 10)[..., :2], rb, rm).all(axis=1)
    assert old[0]                                   # the 10-pose check misses the wall ...
    assert not sweep.dubins_free(ws, through_wall, rb, rm)[0]     # ... the 0.1 m one does not
    through_gap = dubins.shortest(np.array([[-1.0, 0.5, 0.0]]), np.array([[2.0, 0.5, 0.0]]), 0.3)
    assert not sweep.dubins_free(ws, through_gap, rb, rm)[0]      # 0.30 m gap < 2 (0.12 + 0.10) m
    near_side = dubins.shortest(np.array([[-1.0, 0.5, 0.0]]), np.array([[-0.2, -1.0, math.pi]]), 0.3)
    assert sweep.dubins_free(ws, near_side, rb, rm)[0]


def test_a_throw_into_a_wall_slides_along_it():
    half, r = (HX, HY), 0.075
    p = np.array([[HX - 0.09, 1.0]])
    # 30° into the right wall: contact at once, the normal speed is lost and WALL_LOSS x it of the
    # tangential speed; the rest of the travel scales with the kept speed squared
    sn, cs = 0.5, math.sqrt(0.75)
    q = p + 0.8 * np.array([[sn, -cs]])
    out = walls.deflect(half, r, p, q)
    keep = cs - walls.WALL_LOSS * sn
    t = 0.013 / (0.8 * sn)                          # the chord's share before the disc touches
    assert out[0, 0] == pytest.approx(HX - r - 0.002)
    assert out[0, 1] == pytest.approx(1.0 - 0.8 * cs * t - (1 - t) * 0.8 * keep ** 2, abs=1e-6)
    steep = walls.deflect(half, r, p, p + 0.8 * np.array([[math.sqrt(0.5), -math.sqrt(0.5)]]))
    assert steep[0, 1] == pytest.approx(1.0 - 0.013, abs=1e-3)     # at 45° it stops where it hits
    # along the wall and away from it: unchanged; a glancing slide that reaches a corner stops there
    along = p + np.array([[0.0, -0.8]])
    assert np.array_equal(walls.deflect(half, r, p, along), along)
    away = p + np.array([[-0.6, -0.5]])
    assert np.array_equal(walls.deflect(half, r, p, away), away)
    top = np.array([[HX - 0.3, HY - 0.09]])
    corner = walls.deflect(half, r, top, top + np.array([[0.79, 0.1]]))
    assert corner[0, 0] == pytest.approx(HX - r - 0.002) and corner[0, 1] <= HY - r
    # particles (k, P, 3) keep theta; a start already closer than the contact line stays where it is
    parts = np.zeros((2, 3, 3))
    parts[..., :2] = p[0] + np.array([0.5, -0.5])
    parts[..., 2] = 1.25
    res = walls.deflect(half, r, np.broadcast_to(np.r_[p[0], 0.0], (2, 3, 3)), parts)
    assert res.shape == (2, 3, 3) and np.all(res[..., 2] == 1.25) and np.all(res[..., 0] <= HX - r)
    pressed = np.array([[HX - r - 0.0005, 0.0]])
    assert walls.deflect(half, r, pressed, pressed + [[0.3, 0.0]])[0, 0] == pytest.approx(pressed[0, 0])


def test_a_deflected_step_is_re_aimed_where_it_was_thrown(model):
    prim = model.primitive("U2")
    before = np.array([HX - 0.09, 1.0, 0.0])
    phi = -math.pi / 4
    mu = prim.nominal(np.array([0.0]), -1)[0]
    c, s = math.cos(phi), math.sin(phi)
    free = before[:2] + [c * mu[0] - s * mu[1], s * mu[0] + c * mu[1]]
    landed = walls.deflect((HX, HY), 0.075, before[None, :2], free[None])[0]
    assert not np.allclose(landed, free)
    aim = walls.aim_point((HX, HY), 0.075, "strike", before, phi, mu, landed)
    assert np.allclose(aim, free)
    other = (0.0, 0.0)                            # a step whose after is not the slide: aimed at itself
    assert np.allclose(walls.aim_point((HX, HY), 0.075, "strike", before, phi, mu, other), other)
    assert np.allclose(walls.aim_point((HX, HY), 0.075, "drag", before, phi, mu, landed), landed)


def test_when_nothing_applies_the_error_names_the_primitive_and_the_check(model):
    sc = load_scenario("paper_stuck_corner")
    with pytest.raises(BadInput) as e:
        Planner(sc, primitives=("U0", "U1"), nodes=400).plan()
    msg = str(e.value)
    assert "no primitive applies from the start" in msg
    assert "U0: approach pose rules out the last" in msg and "U1: approach pose rules out the last" in msg
    assert "(object path " in msg


def test_describe_and_windows():
    phi = np.linspace(0, 2 * math.pi, 8, endpoint=False)
    ok = np.array([1, 1, 0, 0, 0, 0, 0, 1], bool)
    r = A.Applicability("U2", phi, {"object path": ok, "car path": np.ones(8, bool)})
    assert r.windows() == [(315.0, 405.0)]
    assert r.describe() == "U2: 3 of 8 directions, 315-45°"
    none = A.Applicability("U1", phi, {"object path": ok, "car path": np.zeros(8, bool)})
    assert none.blocker() == "car path"
    assert none.describe() == "U1: car path rules out the last 3 of 8 directions (object path 3, car path 0)"


def test_a_re_aimed_strike_whose_approach_leaves_the_arena_does_not_fit(model):
    """paper_stuck_corner, seed 1 (run 2): re-aimed from (2.515, 1.449) the strike's approach pose lay
    beyond the top wall and the car drove into it; the planner now checks the car again. (Then 250° with
    the 0.44 m reach; with the aimed 0.84 m reach of the grip-limited strike circle, 225°.)"""
    ws = Workspace.from_arena(ARENA)
    (u2,) = make_actions(model, ("U2",))
    obj = (2.515, 1.449, 0.0)
    appr = u2.primitive.approach_pose(np.array([obj]), np.array([math.radians(225)]), np.array([-1]))[0]
    assert appr[1] > HY
    assert not A.car_fits(ws, model, u2, obj, math.radians(225), 0.0, (1.92, 0.92, 0.0))
    assert A.car_fits(ws, model, u2, obj, math.radians(275), 0.0, (2.54, 0.65, 0.0))


def test_backing_off_never_leaves_the_fence():
    """After a strike out of the corner the object lay ahead of the car and the top wall behind it: the
    0.35 m back-off drove the car into the wall and its segment timed out (run 2). It is shortened now."""
    from groundstation.planning.validity import Clearance, back_off_move

    fence = Clearance((HX, HY), margin=0.2, avoid=((2.40, 1.557, 0.30),))
    car = (2.40, 1.77, -math.pi / 2)               # heading down, the object just ahead, the top wall 0.365 m behind
    assert back_off_move(car, fence) == pytest.approx(-0.20)       # 0.35 m would end 0.015 m from the wall
    open_space = Clearance((HX, HY), margin=0.2, avoid=((0.0, -0.2, 0.30),))
    assert back_off_move((0.0, 0.0, -math.pi / 2), open_space) == -0.35
    boxed = Clearance((HX, HY), margin=0.2, avoid=((2.40, 1.80, 0.30),))
    assert back_off_move((2.40, 1.96, -math.pi / 2), boxed) == 0.0     # no room at all: no move


def test_a_colliding_shortest_word_gives_way_to_a_clear_one(model):
    """0.55 m below the top wall, heading up and left: the shortest word (RSR) loops over the wall, LSL
    (0.33 m longer) stays below it; the tree now takes that one (the executive would drive it)."""
    ws = Workspace.from_arena(ARENA)
    rb = model.robot.body_radius
    q0, q1 = np.array([[0.0, 1.59, 2.02]]), np.array([[0.19, 1.66, 2.46]])
    short = dubins.shortest(q0, q1, 0.3)
    assert not sweep.dubins_free(ws, short, rb)[0]
    ok, alt = sweep.clear_words(ws, short, rb)
    assert ok[0] and dubins.WORDS[short.word[0]] == "RSR" and dubins.WORDS[alt.word[0]] == "LSL"
    assert alt.length[0] == pytest.approx(short.length[0] + 0.33, abs=0.01)
    assert sweep.dubins_free(ws, alt, rb)[0]
    assert np.allclose(dubins.endpoint(alt.q0, alt.types(), alt.seg, 0.3)[0, :2], q1[0, :2], atol=1e-6)
    boxed = dubins.shortest(np.array([[0.0, HY - 0.13, 0.0]]), np.array([[0.0, HY - 0.13, math.pi]]), 0.3)
    ok, same = sweep.clear_words(ws, boxed, rb)
    assert not ok[0] and same.word[0] == boxed.word[0]       # nothing fits: the path is kept, refused

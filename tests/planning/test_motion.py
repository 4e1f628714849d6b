"""Robot motion descriptions the fleet layer compiles into motion scripts (docs/interfaces.md §3)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.planning.models import load_model
from groundstation.planning.motion import describe, trace

MODEL = load_model("paper")
obj_pose = st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0, 6.28))


@settings(max_examples=30, deadline=None)
@given(obj_pose, st.floats(0, 2 * math.pi), st.sampled_from([-1, 1]), st.floats(0.04, 0.25))
def test_u0_wrap_drag_reverse(obj, phi, sense, d):
    m = describe(MODEL.primitive("U0"), obj, phi, sense, d, MODEL)
    arc, drag, back = m.segments
    assert (arc.kind, drag.kind, back.kind) == ("ARC", "LINE", "LINE")
    assert (arc.x, arc.y) == pytest.approx(obj[:2]) and arc.radius == pytest.approx(0.20)
    assert arc.sweep == pytest.approx(sense * math.pi)
    # the wrap arc from the approach pose ends where the drag starts
    end = trace(m.approach_pose, (arc,))[-1][1][-1]
    assert math.dist(end, m.start_pose[:2]) < 1e-9
    # the drag is 2d along phi at the drag speed, then u0+ reverses over the tail
    assert math.dist((drag.x, drag.y), m.start_pose[:2]) == pytest.approx(2 * d)
    assert math.atan2(drag.y - m.start_pose[1], drag.x - m.start_pose[0]) % (2 * math.pi) == \
        pytest.approx(phi % (2 * math.pi), abs=1e-6) or d < 1e-6
    assert drag.speed == pytest.approx(0.4) and drag.end == "DISTANCE"
    assert back.speed < 0 and back.phase == "u+"
    assert m.geometry["drag_distance"] == pytest.approx(2 * d)


@pytest.mark.parametrize("sense", [-1, 1])
def test_u1_drags_until_the_object_stops(sense):
    m = describe(MODEL.primitive("U1"), (0.0, 0.0, 0.0), 0.5, sense, 0.0, MODEL)
    kinds = [(s.kind, s.end) for s in m.segments]
    assert kinds == [("ARC", "DISTANCE"), ("LINE", "OBJECT_STOPPED")]
    assert m.segments[1].end_arg > 0 and m.segments[1].timeout > 0


@pytest.mark.parametrize("sense", [-1, 1])
def test_u2_strike_circle(sense):
    phi = 1.0
    after = (0.8 * math.cos(phi), 0.8 * math.sin(phi), 0.0)
    m = describe(MODEL.primitive("U2"), (0.0, 0.0, 0.0), phi, sense, 0.0, MODEL, after)
    strike = m.segments[0]
    assert strike.kind == "STRIKE" and strike.speed >= 1.5
    assert strike.radius == pytest.approx(0.30)
    assert strike.sweep == pytest.approx(sense * 1.5 * 2 * math.pi)
    # the robot starts on its strike circle, and the circle's centre lies beside the object
    assert math.dist(m.approach_pose[:2], (strike.x, strike.y)) == pytest.approx(0.30)
    assert math.dist((0.0, 0.0), (strike.x, strike.y)) == pytest.approx(0.75)
    # u+ leads to the predicted rest pose next to the struck object
    rest = [s for s in m.segments if s.phase == "u+"]
    assert rest
    pts = trace(m.approach_pose, m.segments)
    assert math.dist(pts[-1][1][-1], m.end_pose[:2]) < 0.02

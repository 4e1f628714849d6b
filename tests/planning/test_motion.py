"""Robot motion descriptions the fleet layer compiles into motion scripts (docs/interfaces.md §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.planning.models import load_model
from groundstation.planning.motion import describe, trace
from protocol import script as S

MODEL = load_model("paper")
obj_pose = st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0, 6.28))


@settings(max_examples=30, deadline=None)
@given(obj_pose, st.floats(0, 2 * math.pi), st.sampled_from([-1, 1]), st.floats(0.04, 0.25))
def test_u0_wrap_drag_reverse(obj, phi, sense, d):
    u0 = MODEL.primitive("U0")
    m = describe(u0, obj, phi, sense, d, MODEL)
    pre = [sg for sg in m.segments if sg.phase == "u-"]
    (drag,) = [sg for sg in m.segments if sg.phase == "u"]
    (back,) = [sg for sg in m.segments if sg.phase == "u+"]
    arc = pre[-1]
    assert arc.kind == "ARC" and drag.kind == "LINE" and back.kind == "LINE"
    arc, drag, back = arc.segment, drag.segment, back.segment          # what goes on the wire
    assert (arc.x, arc.y) == pytest.approx(obj[:2], abs=1e-4)
    assert arc.arg == pytest.approx(sense * u0.geometry.get("wind_turns", 1.0) * 2 * math.pi)
    # u- from the approach pose reaches the start pose on the wrap circle, then wraps round the object
    pts = trace(m.approach_pose, tuple(pre))
    assert math.dist(pts[-1][1][0], m.start_pose[:2]) < 2e-4                 # the 1e-4 m wire grid
    assert math.dist(pts[-1][1][-1], obj[:2]) == pytest.approx(u0.geometry["wrap_radius"], abs=3e-4)
    # the drag pulls 2d along phi on the line `pull_offset` beside the object (0: the object's own
    # line) at the drag speed, then u0+ reverses a little over the tail
    off = -sense * u0.pull_offset()
    pull = (obj[0] - math.sin(phi) * off, obj[1] + math.cos(phi) * off)
    assert math.dist((drag.x, drag.y), pull) == pytest.approx(2 * d, abs=2e-4)
    heading = math.atan2(drag.y - pull[1], drag.x - pull[0])
    assert abs((heading - phi + math.pi) % (2 * math.pi) - math.pi) < 5e-3
    assert drag.speed == pytest.approx(0.4) and drag.end == S.END_NAMES.index("DISTANCE")
    assert back.speed < 0 and m.segments[-1].phase == "u+"
    assert m.geometry["drag_distance"] == pytest.approx(2 * d)
    # the planner's geometry agrees with the description the executor gets
    o, ph, sn = np.array([obj]), np.array([phi]), np.array([sense])
    assert np.allclose(u0.approach_pose(o, ph, sn)[0], m.approach_pose)
    assert np.allclose(u0.start_pose(o, ph, sn)[0], m.start_pose)


@pytest.mark.parametrize("sense", [-1, 1])
def test_u1_drags_until_the_object_stops(sense):
    m = describe(MODEL.primitive("U1"), (0.0, 0.0, 0.0), 0.5, sense, 0.0, MODEL)
    kinds = [(s.kind, s.end) for s in m.segments]
    assert kinds[-2:] == [("ARC", "DISTANCE"), ("LINE", "OBJECT_STOPPED")]
    assert m.segments[-1].segment.arg > 0 and m.segments[-1].segment.timeout > 0 and m.segments[-1].phase == "u"


@pytest.mark.parametrize("sense", [-1, 1])
def test_u2_strike_circle(sense):
    u2 = MODEL.primitive("U2")
    g = u2.geometry
    phi = 1.0
    after = (0.8 * math.cos(phi), 0.8 * math.sin(phi), 0.0)
    m = describe(u2, (0.0, 0.0, 0.0), phi, sense, 0.0, MODEL, after)
    strike = next(s for s in m.segments if s.kind == "STRIKE").segment
    assert strike.speed >= 1.5
    assert strike.z == pytest.approx(g["strike_radius"])
    assert strike.arg == pytest.approx(sense * g["strike_turns"] * 2 * math.pi)
    # the strike circle's centre lies beside the object; the robot enters it from the run-up
    assert math.dist((0.0, 0.0), (strike.x, strike.y)) == pytest.approx(g["strike_reach"], abs=2e-4)
    assert math.dist(m.start_pose[:2], (strike.x, strike.y)) == pytest.approx(g["strike_radius"], abs=2e-4)
    o, ph, sn = np.zeros((1, 3)), np.array([phi]), np.array([sense])
    assert np.allclose(u2.approach_pose(o, ph, sn)[0], m.approach_pose)
    # the robot stops where the strike ends: the planner's predicted rest pose
    pts = trace(m.approach_pose, m.segments)
    assert math.dist(pts[-1][1][-1], m.end_pose[:2]) < 0.02


@pytest.mark.parametrize("sense", [-1, 1])
def test_u2_lead_in_lays_the_chain_out_before_the_standing_start(sense):
    u2 = MODEL.primitive("U2")
    g = u2.geometry
    lead = g["strike_lead_in"]
    assert lead == pytest.approx(0.80)                       # calibration/models/paper.json
    phi = 0.4
    m = describe(u2, (0.2, -0.3, 0.0), phi, sense, 0.0, MODEL)
    kinds = [s.kind for s in m.segments]
    assert kinds == ["LINE", "HOLD", "LINE", "STRIKE"]
    lead_line, _, runup, _ = (s.segment for s in m.segments)
    assert lead_line.speed == pytest.approx(MODEL.robot.nav_speed) and runup.speed >= 1.5
    # the lead-in is straight, on the run-up's line, and `strike_lead_in` long
    stop = (lead_line.x, lead_line.y)
    assert math.dist(m.approach_pose[:2], stop) == pytest.approx(lead, abs=2e-4)
    h = m.approach_pose[2]
    assert math.atan2(stop[1] - m.approach_pose[1], stop[0] - m.approach_pose[0]) == pytest.approx(
        math.atan2(math.sin(h), math.cos(h)), abs=5e-4)
    assert math.dist(stop, (runup.x, runup.y)) == pytest.approx(g.get("strike_runup", 0.5), abs=2e-4)
    # u- must end turning like the strike (the chain then trails on the same side every time)
    assert m.geometry["final_turn"] == sense
    # the planner's approach pose and init length include the lead-in
    o, ph, sn = np.array([[0.2, -0.3, 0.0]]), np.array([phi]), np.array([sense])
    assert np.allclose(u2.approach_pose(o, ph, sn)[0], m.approach_pose)
    assert u2.extra_init_length() == pytest.approx(lead + g.get("strike_runup", 0.5))


def test_u2_without_lead_in_stops_on_the_run_up_line():
    import json

    from groundstation.planning.models import models_dir, parse_model

    doc = json.loads((models_dir() / "paper.json").read_text())
    doc["primitives"]["U2"]["strike_lead_in_cm"] = 0.0
    model = parse_model(doc, "paper.json without lead-in")
    m = describe(model.primitive("U2"), (0.0, 0.0, 0.0), 0.0, -1, 0.0, model)
    assert [s.kind for s in m.segments] == ["HOLD", "LINE", "STRIKE"]
    assert "final_turn" not in m.geometry
    doc["primitives"]["U2"]["strike_lead_in_cm"] = -5.0
    with pytest.raises(Exception, match="strike_lead_in_cm"):
        parse_model(doc, "bad")

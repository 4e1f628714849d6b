"""Fence breach handling on the ground station: named as a breach, and a recovery that only comes back."""

from __future__ import annotations

import math

import pytest

from groundstation.fleet import fence as F
from groundstation.fleet import scripts as FS
from groundstation.fleet.session import CarSession
from groundstation.fleet.words import fault_words
from protocol import messages as M

FENCE = (2.59, 2.135)


def test_a_breach_reads_as_one():
    assert "FENCE: geofence breach" in fault_words(M.TAILBOT_FAULT_FENCE, 7)
    s = CarSession("r1", (1, 1))
    s.receive(1.0, "TAILBOT_FAULT", 1, 1, {"code": M.TAILBOT_FAULT_TIMEOUT, "detail": 1, "time_boot_ms": 5})
    assert F.breach(s, 0) is None
    s.receive(2.0, "TAILBOT_FAULT", 1, 1, {"code": M.TAILBOT_FAULT_FENCE, "detail": 7, "time_boot_ms": 9})
    assert F.breach(s, 0)["detail"] == 7 and F.breach(s, 2) is None
    assert F.fence_of(s) == FENCE                                   # the firmware defaults until read


@pytest.mark.parametrize("pose", [(-1.79, 2.16, math.pi / 2), (-1.79, 2.16, -math.pi / 2), (-1.79, 2.16, math.pi),
                                  (-1.79, 2.16, 0.1), (2.62, 0.5, 0.0), (2.62, -0.5, 2.5), (-2.0, -2.2, -2.0)])
def test_back_inside_never_goes_further_out_and_ends_inside(pose):
    comp = F.back_inside(pose, FENCE, 9)
    pts = FS.sample_script(pose, comp.script)
    outs = [F.outside_by((p[0], p[1], p[2]), FENCE) for p in pts]
    start = F.outside_by(pose, FENCE)
    assert max(outs) <= max(start, 0.0) + 0.05                      # what the firmware allows a recovery
    assert outs[-1] <= -0.2, (pose, outs[-1])                       # ends well inside


class _Dispatcher:
    def __init__(self) -> None:
        self.jobs: list = []

    def dispatch(self, car, script, *, label="", needs_tracking=True):
        from groundstation.fleet.dispatch import Job

        self.jobs.append(Job(car, script, label=label, needs_tracking=needs_tracking))
        return self.jobs[-1]


def _executive():
    from types import SimpleNamespace

    from groundstation.executive_multi import MultiObjectExecutive
    from groundstation.fleet.dispatch import Job
    from groundstation.scenario import load_scenario

    sc = load_scenario("paper_split")
    sessions = {c: CarSession(c, (i + 1, 1)) for i, c in enumerate(("r1", "r2"))}
    fleet = SimpleNamespace(links={c: SimpleNamespace(session=s) for c, s in sessions.items()},
                            dispatcher=_Dispatcher(), assign=lambda *a, **k: None, assignments={})
    events = []
    ex = MultiObjectExecutive(sc, fleet, SimpleNamespace(steps=[]), {"r1": 1, "r2": 2},
                              event=lambda t, kind, **d: events.append((kind, d)))
    ex.state, ex._poses = "running", {"r1": (-1.79, 2.16, math.pi / 2), "r2": (0.0, 0.0, 0.0)}
    failed = Job("r1", F.back_inside((0.0, 2.3, 0.0), FENCE, 5).script, label="transfer", state="failed",
                 reason="failed: fault code 12 FENCE", start=object())
    ex.jobs = [failed]
    ex._deadline = 1e9
    sessions["r1"].receive(1.0, "TAILBOT_FAULT", 1, 1, {"code": M.TAILBOT_FAULT_FENCE, "detail": 7, "time_boot_ms": 9})
    return ex, fleet, events


def test_a_breach_brings_the_car_back_inside_once_then_stops_the_run():
    ex, fleet, events = _executive()
    ex._watch(2.0)
    (rec,) = fleet.dispatcher.jobs
    assert rec.car == "r1" and rec.label == "fence_recovery" and rec.state == "queued"   # not dropped with the step
    assert [k for k, _ in events] == ["fence_recovery"] and not ex.done
    pts = FS.sample_script(ex._poses["r1"], rec.script)
    assert F.outside_by(tuple(pts[-1]), FENCE) < -0.2
    rec.state = "failed"                                                 # the recovery fails too: stop at once
    ex._watch(3.0)
    assert ex.done and not ex.out.success
    assert "r1 breached the geofence at (-1.79, 2.16)" in ex.out.reason and "back inside failed" in ex.out.reason


def test_a_docked_car_outside_the_fence_stops_the_run_at_once():
    ex, fleet, events = _executive()
    ex._hall["r1"] = 2
    ex._watch(2.0)
    assert fleet.dispatcher.jobs == [] and ex.done and "docked to its partner" in ex.out.reason


def test_a_single_object_run_stops_at_a_breach_instead_of_retrying():
    from types import SimpleNamespace

    from groundstation.executive import SingleObjectExecutive
    from groundstation.fleet.dispatch import Job
    from groundstation.scenario import load_scenario

    sc = load_scenario("paper_fig3_9")
    s = CarSession("r1", (1, 1))
    fleet = SimpleNamespace(links={"r1": SimpleNamespace(session=s)}, assign=lambda *a, **k: None)
    planner = SimpleNamespace(retry_step=lambda: None)
    ex = SingleObjectExecutive(sc, fleet, planner)
    step = SimpleNamespace(name="push", phi=0.0, object_after=(0, 0, 0), object_before=(0, 0, 0))
    ex.state, ex._current, ex._faults_before = "running", step, 0
    ex._job = Job("r1", F.back_inside((0.0, 2.3, 0.0), FENCE, 5).script, state="failed", reason="fence")
    s.receive(1.0, "TAILBOT_FAULT", 1, 1, {"code": M.TAILBOT_FAULT_FENCE, "detail": 2, "time_boot_ms": 9})
    ex._watch(2.0)
    assert ex.done and not ex.out.success and "breached the geofence" in ex.out.reason


def test_a_recovery_that_timed_out_inside_the_fence_counts_as_back_inside():
    ex, fleet, events = _executive()
    ex._watch(2.0)
    (rec,) = fleet.dispatcher.jobs
    rec.state, rec.reason = "failed", "failed: fault code 1 TIMEOUT"          # its last segment timed out ...
    ex._poses["r1"] = (-1.8, 1.8, -math.pi / 2)                              # ... with the car 0.33 m inside
    ex._watch(3.0)
    ex._watch(3.1)                                                            # judged once
    assert not ex.done and [k for k, _ in events].count("fence_recovered") == 1


def test_the_plan_margin_is_named_and_derived():
    # what lies between the nominal path and the estimate the firmware judges the fence on
    assert F.FENCE_MARGIN == pytest.approx(F.ESTIMATE_JUMP + F.TRACK_ERROR + F.CAR_HALF_WIDTH)
    assert F.FENCE_MARGIN > F.ESTIMATE_JUMP                # more than the measured jump alone
    # a 5 m arena: x by the walls (2.5 - 0.45), y by the fence (2.135 - margin); a smaller fence wins
    assert F.plan_box((2.5, 2.5), 0.45) == pytest.approx((2.05, FENCE[1] - F.FENCE_MARGIN))
    assert F.plan_box((2.5, 2.5), 0.45, (1.5, 1.2)) == pytest.approx((1.5 - F.FENCE_MARGIN, 1.2 - F.FENCE_MARGIN))


def test_transits_of_a_step_keep_the_margin_inside_the_fence():
    """Solo transits near the top of a 5 m arena (FENCE_Y 2.135 m lies 0.365 m inside the wall): each compiled
    path keeps FENCE_MARGIN inside the fence; with the walls-only box (a fence beyond the walls) the same
    transits ran 0.10-0.14 m from the fence (found by sampling starts and goals, seed 1)."""
    from groundstation.fleet.actions import StepContext, compile_step
    from groundstation.fleet.dispatch import ScriptIds
    from groundstation.mocct.plan import Action

    def top(start, goal, fence):
        act = Action(("r1",), "transit", "r1", "o1", (), [start[:2], goal], 3.0)
        ctx = StepContext({}, (2.5, 2.5), {"r1": 0.7}, fence=fence)
        out = compile_step([act], {"r1": start}, {"r1": 1}, ScriptIds(1), ctx)
        return max(p[1] for p in FS.sample_script(start, out[0].scripts["r1"].script))

    for start, goal in [((0.94, 1.42, -0.02), (-1.21, 1.61)), ((-0.11, 1.45, 2.89), (-0.31, 1.43)),
                        ((0.13, 1.5, 2.27), (1.24, 1.68))]:
        assert top(start, goal, None) <= FENCE[1] - F.FENCE_MARGIN + 0.01, (start, goal)
        assert top(start, goal, (2.59, 9.0)) > FENCE[1] - 0.15, (start, goal)       # walls only: too close
    wide = StepContext({}, (2.5, 2.5), {"r1": 0.7}, fence=(2.59, 9.0))
    assert wide.keep_inside().half_size == pytest.approx((2.05, 2.05))


def test_a_lost_fault_frame_still_reads_as_an_interruption():
    """One car's radio out mid-tow: its TAILBOT_FAULT went out while the link was down, but its script's
    final status (repeated at 1 Hz) carries the fault as its reason; that is a recoverable interruption."""
    from groundstation.executive import interruption
    from groundstation.fleet.dispatch import Job
    from protocol import script as S

    s = CarSession("r2", (2, 1))
    job = Job("r2", S.Script(7, [S.Segment(S.HOLD, 0.0, 0, 5.0)]), state="failed",
              reason="failed: script failed at segment 2 (reason 3)")
    assert interruption(job, s, 0, False) is None                    # nothing heard yet: not judged
    s.receive(5.0, "TAILBOT_SCRIPT_STATUS", 2, 1, {"script_id": 7, "state": 3, "segment": 2, "n_segments": 9,
                                                   "progress": 0.4, "distance": 1.0, "reason": M.TAILBOT_FAULT_POSE_LOST})
    assert interruption(job, s, 0, False) == "pose feedback lost"
    s.receive(6.0, "TAILBOT_SCRIPT_STATUS", 2, 1, {"script_id": 7, "state": 3, "segment": 2, "n_segments": 9,
                                                   "progress": 0.4, "distance": 1.0, "reason": M.TAILBOT_FAULT_TIMEOUT})
    assert interruption(job, s, 0, False) is None                    # a timed-out segment is the plan's


def test_docking_sees_the_arena_less_the_fence_margin():
    """mocct/docking.py keeps its own wall margin off the half sizes it is given; it is given the plan box
    plus that margin for its dock spots, so they keep FENCE_MARGIN inside the fence too."""
    from groundstation.fleet.actions import StepContext

    ctx = StepContext({}, (2.5, 2.5), {"r1": 0.7})
    hx, hy = ctx.fenced_half
    assert hx == pytest.approx(2.5)                                  # x: the walls bind (FENCE_X 2.59 m)
    assert hy - ctx.wall_margin == pytest.approx(FENCE[1] - F.FENCE_MARGIN)      # y: the fence does

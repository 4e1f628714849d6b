"""calibration/loop.py with a fake fleet: the primitive frame, the unwrapped rotation, φ choice, the
operator request and every rejection rule; the lab shell's Ctrl-C (emergency stop, records kept)."""

from __future__ import annotations

import math
import os
import signal
from dataclasses import dataclass, field

import numpy as np
import pytest

from calibration.loop import CalibrationExecutive, LoopConfig, choose_phi, primitive_frame, scramble_script
from groundstation.fleet import scripts as FS
from groundstation.fleet.dispatch import Job
from groundstation.planning.models import load_model
from groundstation.scenario import load_scenario

SC = load_scenario("paper_fig3_9")
MODEL = load_model("paper")


@dataclass
class FakeOp:
    done: bool = True
    ok: bool = True
    error: str | None = None


class FakeSession:
    def __init__(self) -> None:
        self.aborted: list[int] = []
        self.lost = False

    def arm(self, now: float) -> FakeOp:
        return FakeOp()

    def abort(self, now: float, sid: int = 0) -> FakeOp:
        self.aborted.append(sid)
        return FakeOp()


@dataclass
class FakeLink:
    session: FakeSession = field(default_factory=FakeSession)


class FakeDispatcher:
    def __init__(self, session: FakeSession) -> None:
        self.jobs: list[Job] = []
        self.sessions = {"r1": session}

    def dispatch(self, car: str, script, *, label: str = "", group=None, needs_tracking: bool = True) -> Job:
        job = Job(car, script, label=label)
        self.jobs.append(job)
        return job


class FakeFleet:
    def __init__(self) -> None:
        self.links = {"r1": FakeLink()}
        self.dispatcher = FakeDispatcher(self.links["r1"].session)
        self.assigned: dict[str, str | None] = {}
        self.interrupted: list[str] = []

    def assign(self, car: str, target: str | None = None, partner: str | None = None) -> None:
        self.assigned[car] = target

    def interrupt(self, now: float, reason: str = "") -> None:
        self.interrupted.append(reason)


OBJ0 = (-1.0, 1.0, 0.0)
CAR0 = (-1.6, 1.0, 0.0)


def _exec(**cfg) -> tuple[CalibrationExecutive, FakeFleet, list]:
    fleet = FakeFleet()
    events: list = []
    ex = CalibrationExecutive(SC, fleet, "U1", MODEL, config=LoopConfig(scramble=cfg.pop("scramble", False), **cfg),
                              event=lambda t, kind, **kw: events.append((t, kind, kw)))
    return ex, fleet, events


def _to_dispatch(ex: CalibrationExecutive, fleet: FakeFleet, obj=OBJ0, car=CAR0) -> tuple[float, Job]:
    """Arm, start run 0 and feed rested poses until the primitive is dispatched."""
    t = 0.0
    ex.update(t, {}, {})                                  # sends ARM
    ex.update(t, {}, {})                                  # sees the ACK
    assert ex.ready and fleet.assigned == {"r1": "o1"}
    ex.start_run(0, 7, t)
    while ex.state != "running":
        t += 0.1
        ex.update(t, {"r1": car, "o1": obj}, {"r1": True, "o1": True})
        assert t < 5
    return t, fleet.dispatcher.jobs[-1]


def test_primitive_frame_rotates_into_phi():
    # object pushed 20 cm along phi = 90 deg (north) and 5 cm to its left (west): (20, 5) in the frame
    disp, rel = primitive_frame((1.0, 1.0, 0.3), math.pi / 2, (0.95, 1.2, 0.0), (0.95, 2.0, math.pi / 2 + 0.1), -7.0)
    assert disp == pytest.approx((20.0, 5.0, -7.0))
    assert rel == pytest.approx((80.0, 0.0, 0.1))
    disp, _ = primitive_frame((0, 0, 0), 0.0, (0.1, -0.02, 0), (0.5, 0, 0), 0.0)
    assert disp[:2] == pytest.approx((10.0, -2.0))


def test_choose_phi_keeps_the_end_inside_and_prefers_the_centre():
    prim = MODEL.primitive("U1")
    phi, rm, end = choose_phi(SC, prim, MODEL, (2.1, 0.0, 0.0), (1.5, 0.5, 0.0))
    assert SC.arena.contains(end[0], end[1], 0.35) and SC.arena.contains(*rm.approach_pose[:2], 0.35)
    assert end[0] < 2.1                                 # the drag takes it away from the east wall
    # the same compile as the executive: segments start at the approach pose the Dubins u- reaches
    comp = FS.compile_robot_motion(rm, (1.5, 0.5, 0.0), 1, FS.CarLimits())
    assert len(comp.script.segments) >= len(rm.segments)
    tiny = type(SC)(**{**SC.__dict__, "arena": type(SC.arena)(size=(0.8, 0.8))})
    assert choose_phi(tiny, prim, MODEL, (0.0, 0.0, 0.0), (0.3, 0.0, 0.0)) is None


def test_scramble_stays_inside_and_clear_of_the_object():
    cfg = LoopConfig()
    for seed in range(6):
        s = scramble_script(SC, CAR0, OBJ0, np.random.default_rng(seed), 9, FS.CarLimits(), cfg)
        assert s is not None and s.script_id == 9
        pts = FS.sample_script(CAR0, s)
        assert np.all(np.hypot(pts[:, 0] - OBJ0[0], pts[:, 1] - OBJ0[1]) > cfg.scramble_clearance - 0.02)
        assert np.all(np.abs(pts[:, 0]) < SC.arena.size[0] / 2) and np.all(np.abs(pts[:, 1]) < SC.arena.size[1] / 2)
    a = scramble_script(SC, CAR0, OBJ0, np.random.default_rng(1), 9, FS.CarLimits(), cfg)
    b = scramble_script(SC, CAR0, OBJ0, np.random.default_rng(1), 9, FS.CarLimits(), cfg)
    assert a == b                                       # seeded


def test_a_run_records_the_unwrapped_rotation_in_the_primitive_frame():
    ex, fleet, events = _exec()
    t, job = _to_dispatch(ex, fleet)
    assert job.label == "U1" and job.script.target == 40
    phi = ex.run.phi
    c, s = math.cos(phi), math.sin(phi)
    # the object winds clockwise through 1.4 turns (every step < pi, the total far beyond 2 pi) while moving
    n, total = 60, -8.8
    for k in range(1, n + 1):
        t += 0.1
        f = k / n
        o = (OBJ0[0] + c * 0.25 * f - s * 0.1 * f, OBJ0[1] + s * 0.25 * f + c * 0.1 * f,
             math.remainder(total * f, 2 * math.pi))
        car = (CAR0[0] + f * (o[0] + c * 0.8 - CAR0[0]), CAR0[1] + f * (o[1] + s * 0.8 - CAR0[1]), phi)
        ex.update(t, {"r1": car, "o1": o}, {"r1": False, "o1": False})
    job.state = "finished"
    rec = None
    while rec is None:
        t += 0.1
        rec = ex.update(t, {"r1": (o[0] + c * 0.8, o[1] + s * 0.8, phi), "o1": o}, {"r1": True, "o1": True})
    assert rec.ok, rec.reason
    assert rec.displacement == pytest.approx((25.0, 10.0, total), abs=1e-4)
    assert rec.robot_end == pytest.approx((80.0, 0.0, 0.0), abs=1e-4)
    assert rec.extra["object_start"] == list(OBJ0) and ex.ready
    assert rec.extra["path_waypoint"][1] == pytest.approx(0.0, abs=1e-3)     # a straight move
    assert [e[1] for e in events if e[1] == "calibration_run"] == ["calibration_run"]


def test_path_waypoint_is_the_furthest_point_from_the_chord():
    from calibration.loop import path_waypoint

    # along x first, then a hook to the right: the worst point is left of the chord (0,0) -> (0.6, -0.2)
    path = [(0.1 * k, 0.0) for k in range(6)] + [(0.55, -0.1), (0.6, -0.2)]
    along, left = path_waypoint((0.0, 0.0, 0.0), (0.6, -0.2, 0.0), path)
    chord = math.hypot(0.6, 0.2)
    ux, uy = 0.6 / chord, -0.2 / chord
    assert left == pytest.approx((-0.5 * uy + 0.0 * ux) / chord, abs=1e-3) and left > 0.2
    assert along == pytest.approx((0.5 * ux) / chord, abs=1e-3)
    assert path_waypoint((0.0, 0.0, 0.0), (0.01, 0.0, 0.0), path) is None      # too short to say


def test_fit_writes_the_median_path_waypoint():
    from calibration.fit import RunRecord, fit_primitive

    recs = [RunRecord(i, i, (60.0 + i, -18.0, -1.6), (-27.0, 20.0, -0.5),
                      extra={"path_waypoint": [0.8 + 0.01 * i, 0.3 + 0.01 * i]}) for i in range(5)]
    model = fit_primitive("U2", recs).model
    assert model.extra["path_waypoint"] == [0.82, 0.32]
    assert "path_waypoint" not in fit_primitive("U2", [RunRecord(i, i, (60.0 + i, 0, 0), None) for i in range(3)]
                                                ).model.extra


def _run_with(ex, fleet, feed, finish_at: int = 20, steps: int = 40):
    t, job = _to_dispatch(ex, fleet)
    rec = None
    for k in range(steps):
        t += 0.1
        if k == finish_at:
            job.state = "finished"
        poses, stopped = feed(k)
        rec = ex.update(t, poses, stopped)
        if rec is not None:
            return rec
    return rec


def _moving(k):
    o = (OBJ0[0] + 0.01 * min(k, 15), OBJ0[1], 0.0)
    return {"r1": CAR0, "o1": o}, {"r1": k > 25, "o1": k > 25}


@pytest.mark.parametrize("name, feed, words", [
    ("gap", lambda k: ({"r1": _moving(k)[0]["r1"]} if 5 <= k < 12 else _moving(k)[0], _moving(k)[1]),
     "o1 not tracked for more than 0.5 s"),
    ("jump", lambda k: ({**_moving(k)[0], "o1": (0.5, 1.0, 0.0)} if k == 8 else _moving(k)[0], _moving(k)[1]),
     "o1 jumped"),
    ("spin", lambda k: ({**_moving(k)[0], "o1": (*_moving(k)[0]["o1"][:2], 2.5)} if k == 8 else _moving(k)[0],
                        _moving(k)[1]), "heading jumped"),
    ("left", lambda k: ({**_moving(k)[0], "o1": (-2.55 + 0.001 * k, 1.0, 0.0)} if k > 3 else _moving(k)[0],
                        _moving(k)[1]), "left the working area"),
    ("still", lambda k: ({"r1": CAR0, "o1": OBJ0}, {"r1": True, "o1": True}), "object never moved"),
])
def test_rejection_rules(name, feed, words):
    ex, fleet, _ = _exec(max_speed=40.0) if name == "left" else _exec()
    rec = _run_with(ex, fleet, feed)
    assert rec is not None and not rec.ok and words in rec.reason, (name, rec)
    assert rec.displacement is None and ex.ready


def test_failed_script_and_no_rest_are_rejected():
    ex, fleet, _ = _exec()
    t, job = _to_dispatch(ex, fleet)
    job.state, job.reason = "failed", "failed: fault code 11 (detail 3)"
    rec = ex.update(t + 0.1, {"r1": CAR0, "o1": OBJ0}, {})
    assert not rec.ok and rec.reason == "script failed: failed: fault code 11 (detail 3)"
    ex2, fleet2, _ = _exec(rest_timeout=2.0)
    rec = _run_with(ex2, fleet2, lambda k: (_moving(k)[0], {"r1": False, "o1": False}), finish_at=1, steps=60)
    assert not rec.ok and "did not come to rest within 2 s" in rec.reason
    ex3, fleet3, _ = _exec(run_timeout=1.0)
    rec = _run_with(ex3, fleet3, _moving, finish_at=99)
    assert not rec.ok and "run timeout" in rec.reason and fleet3.links["r1"].session.aborted


def test_object_outside_the_working_area_is_requested_then_fatal():
    ex, fleet, events = _exec(object_timeout=3.0)
    ex.update(0.0, {}, {})
    ex.start_run(0, 1, 0.0)
    far = (2.5, 2.0, 0.0)                                # in the arena's corner, beyond the margin
    for k in range(1, 10):
        ex.update(0.1 * k, {"r1": CAR0, "o1": far}, {"o1": True, "r1": True})
    assert ex.request is not None and "move object o1 inside the working area" in ex.request
    assert "waiting" in ex.request and [e[1] for e in events].count("object_outside") == 1
    ex.update(1.0, {"r1": CAR0, "o1": OBJ0}, {"o1": False, "r1": True})     # put back, still rolling
    assert ex.state == "check" and ex.request is not None
    ex.update(1.1, {"r1": CAR0, "o1": OBJ0}, {"o1": True, "r1": True})
    assert ex.request is None and ex.state == "settle" and "object_back" in [e[1] for e in events]
    ex2, _, _ = _exec(object_timeout=1.0)
    ex2.update(0.0, {}, {})
    ex2.start_run(0, 1, 0.0)
    for k in range(1, 15):
        ex2.update(0.1 * k, {"r1": CAR0, "o1": far}, {"o1": True})
    assert ex2.fatal is not None and "not back in the working area within 1 s" in ex2.fatal


def test_scramble_runs_before_the_primitive():
    ex, fleet, events = _exec(scramble=True)
    ex.update(0.0, {}, {})
    ex.start_run(0, 3, 0.0)
    ex.update(0.05, {"r1": CAR0, "o1": OBJ0}, {"r1": True, "o1": True})      # armed
    ex.update(0.1, {"r1": CAR0, "o1": OBJ0}, {"r1": True, "o1": True})
    assert ex.state == "scrambling" and fleet.dispatcher.jobs[0].label == "scramble"
    fleet.dispatcher.jobs[0].state = "finished"
    t = 0.1
    while ex.state != "running":
        t += 0.1
        ex.update(t, {"r1": (-1.9, 0.5, 1.0), "o1": OBJ0}, {"r1": True, "o1": True})
    assert [j.label for j in fleet.dispatcher.jobs] == ["scramble", "U1"]
    ids = [j.script.script_id for j in fleet.dispatcher.jobs]
    assert ids[1] == ids[0] + 1                          # fresh ids: the car runs an id once


def test_lab_ctrl_c_stops_the_car_and_keeps_the_runs(tmp_path):
    from calibration.fit import RunRecord
    from calibration.lab import LabExecutor, _Rig
    from calibration.runner import run_campaign

    class Src:
        def __init__(self) -> None:
            self.k = 0

        def read(self):
            self.k += 1
            if self.k == 3:
                os.kill(os.getpid(), signal.SIGINT)     # the operator presses Ctrl-C
            from groundstation.tracking import Frame

            return Frame(self.k, self.k * 0.1, np.zeros((4, 4), np.uint8))

        def close(self) -> None:
            pass

    class Trk:
        def update(self, img, t):
            class St:
                entities: dict = {}

                def poses(self):
                    return {}
            return St()

    fleet = FakeFleet()
    fleet.feed_poses = lambda *a, **k: None
    fleet.poll = lambda now: None
    fleet.close = lambda: None
    ex = LabExecutor("U1", SC, "r1", "tcp:127.0.0.1:9", "0")
    execu = CalibrationExecutive(SC, fleet, "U1", MODEL, config=LoopConfig(scramble=False))
    from groundstation.runtime import CameraPoses, Guards, Runtime, WallClock
    from groundstation.runtime import LoopConfig as RuntimeConfig

    clock = WallClock()
    poses = CameraPoses(Src(), Trk(), clock.now)
    runtime = Runtime(fleet, execu, clock, poses, Guards([]), config=RuntimeConfig(progress_every=0.0),
                      on_cycle=ex._on_cycle)
    ex._rig = _Rig(fleet, poses, execu, runtime)
    done = [RunRecord(0, 1, (1.0, 2.0, -3.0))]

    class Exe:                                             # run 0 was recorded earlier, run 1 is interrupted
        serial_only = True

        def __call__(self, i, seed):
            return done[0].__class__(i, seed, (1.0, 2.0, -3.0)) if i == 0 else ex(i, seed)

    with pytest.raises(KeyboardInterrupt):
        run_campaign(Exe(), 3, tmp_path / "r.jsonl", primitive="U1", executor_name="lab", jobs=None)
    assert fleet.interrupted and "Ctrl-C" in fleet.interrupted[0]
    lines = (tmp_path / "r.jsonl").read_text().splitlines()
    assert len(lines) == 2 and '"run": 0' in lines[1]
    assert ex._rig is None                                 # link and camera closed

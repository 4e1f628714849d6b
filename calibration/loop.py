"""Calibration runs through the real control loop: a sans-IO executive the HIL and lab shells drive.

Why: the `world` executor runs the firmware's executor in-process on truth poses; a lab (or the
full HIL rig) has the tracker, the radio, the Dubins u- from wherever the car happens to be and a
tail in whatever shape the last run left it. `CalibrationExecutive` is that loop, one
`update(now, poses, stopped)` per cycle like `groundstation.executive.SingleObjectExecutive`:
arm the car; per run optionally a short seeded "scramble" drive (Kim 2017 §3.3.4: "random initial
configurations" of robot and tail); wait for the object to rest; choose φ so the model's predicted
end stays inside the arena (preferring the centre); compile the primitive exactly as the executive
does (`describe` + `groundstation.executive.compile_motion`: Dubins u- from the tracked car pose,
same Clearance); dispatch; wait for the script and the object's rest; record a
`calibration.fit.RunRecord` in the primitive frame. Runs whose tracking failed are rejected with
the reason (never averaged in, calibration/fit.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from calibration.fit import RunRecord
from groundstation.executive import compile_motion, u_minus_clearance
from groundstation.fleet import scripts as FS
from groundstation.fleet.arming import Arming
from groundstation.fleet.dispatch import Job, ScriptIds
from groundstation.geometry import TWO_PI, Pose, wrap
from groundstation.planning import dubins
from groundstation.planning import validity as V
from groundstation.scenario import Scenario
from protocol import script as S

EventSink = Callable[..., None]


@dataclass(frozen=True)
class LoopConfig:
    """Timeouts and rejection thresholds of one calibration run (defaults suit the dissertation's car)."""

    arm_timeout: float = 10.0          # s to get the car armed
    scramble: bool = True              # drive to a random nearby pose before each run (bends the tail)
    scramble_distance: tuple[float, float] = (0.5, 0.9)   # m, range of the scramble's target distance
    scramble_margin: float = 0.8       # m: the scramble ends this far inside the arena (room for u-)
    scramble_clearance: float = 0.30   # m, the scramble's path keeps this far from the object (car centre)
    settle_timeout: float = 5.0        # s to wait for the object to rest before a run (then go anyway)
    rest_timeout: float = 10.0         # s after the script for the object and car to rest, else rejected
    run_timeout: float = 120.0         # s from dispatch to a record, else rejected
    max_gap: float = 0.5               # s a car or object may go untracked during a run
    max_speed: float = 4.0             # m/s: a faster change of a tracked position is a jump
    jump_slack: float = 0.05           # m added to max_speed * dt
    min_dt: float = 0.1                # s: shortest dt the jump test uses (cycle times are not capture times)
    max_turn_step: float = 2.0         # rad between two updates: the rotation would be ambiguous
    work_margin: float = 0.15          # m: the working area is the arena shrunk by this
    end_margin: float = 0.35           # m: the predicted object/robot end keeps this far inside the arena
    phi_steps: int = 24                # candidate directions φ
    min_move: float = 0.01             # m: an object that moved less was not hit (rejected)
    object_timeout: float = 300.0      # s to wait for the object in the working area (lab: the operator)
    u0_d_cm: tuple[float, ...] = (6.0, 10.0, 14.0)   # U0's planned object travel d, cycled by run index


@dataclass
class RunState:
    """Measurements of the run in progress (mutable: the executive updates it each cycle)."""

    index: int
    seed: int
    t0: float
    phi: float = 0.0
    param: float = 0.0                 # the primitive's free parameter (U0: planned d, m)
    obj0: Pose | None = None
    predicted: tuple[float, float, float] | None = None
    t_dispatch: float | None = None
    job: Job | None = None
    rotation: float = 0.0              # unwrapped object rotation since dispatch (rad, ccw +)
    last: dict[str, tuple[float, Pose]] = field(default_factory=dict)   # entity -> (t, pose) last tracked
    max_gap: dict[str, float] = field(default_factory=dict)
    problem: str = ""                  # first rejection reason seen (the run goes on to the end)
    script_done_at: float | None = None
    obj1: Pose | None = None           # the object's rest pose at the end (where the next lab run starts)
    u_minus: tuple[str, ...] = ()      # kinds of the compiled u- segments (the approach the car drove)
    path: list[tuple[float, float]] = field(default_factory=list)   # tracked object positions since dispatch
    geometric_s: float | None = None   # the planner's time of u- at nav speed (shortest Dubins + lead-in/wrap)
    pull_m: float | None = None        # U0: the car's planned pull (take_up + 2d)


def primitive_frame(obj0: Pose, phi: float, obj1: Pose, car1: Pose, rotation: float
                    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Displacement (cm, cm, continuous rad) and robot end relative to the object (cm, cm, rad) in the
    primitive frame (object start at the origin, x along φ), as `calibration.fit.RunRecord` stores them."""
    c, s = math.cos(phi), math.sin(phi)
    dx, dy = obj1[0] - obj0[0], obj1[1] - obj0[1]
    rx, ry = car1[0] - obj1[0], car1[1] - obj1[1]
    disp = ((c * dx + s * dy) * 100.0, (-s * dx + c * dy) * 100.0, float(rotation))
    rel = ((c * rx + s * ry) * 100.0, (-s * rx + c * ry) * 100.0, wrap(car1[2] - phi))
    return disp, rel


def path_waypoint(obj0: Pose, obj1: Pose, path: Sequence[tuple[float, float]], min_chord: float = 0.05
                  ) -> tuple[float, float] | None:
    """Where the object's path strays furthest from its chord obj0 -> obj1: (along, left) as fractions
    of the chord length (left of the direction of travel positive); None for a short move.

    Why: a strike does not throw the object straight (in the HIL it runs along φ, then hooks right:
    (0.82, +0.32) of the chord), and the planner checks obstacles along the path it believes in."""
    dx, dy = obj1[0] - obj0[0], obj1[1] - obj0[1]
    chord = math.hypot(dx, dy)
    if chord < min_chord or not path:
        return None
    ux, uy = dx / chord, dy / chord
    best = (0.5, 0.0)
    for x, y in path:
        rx, ry = x - obj0[0], y - obj0[1]
        along, left = (rx * ux + ry * uy) / chord, (-rx * uy + ry * ux) / chord
        if abs(left) > abs(best[1]):
            best = (along, left)
    return (round(min(max(best[0], 0.0), 1.0), 4), round(best[1], 4))


def choose_phi(sc: Scenario, prim: Any, model: Any, obj: Pose, car: Pose, *, steps: int = 24,
               margin: float = 0.35, lim: FS.CarLimits | None = None, param: float = 0.0
               ) -> tuple[float, Any, tuple[float, float, float]] | None:
    """The φ whose predicted object end (model mean), approach pose and robot end keep `margin` inside the
    arena, preferring a u- that keeps the executive's clearance (inside the fence, off the object), then
    ends near the arena centre, then a short u-; None when no φ fits.

    Returns (φ, the RobotMotion `describe` gives for it, the predicted object end pose)."""
    from groundstation.planning.motion import describe

    lim = lim or FS.CarLimits()
    sense = prim.measured_sense
    nom = prim.nominal(np.array([param]))[0]
    best: tuple[float, float, Any, tuple[float, float, float]] | None = None
    for k in range(steps):
        phi = TWO_PI * k / steps
        c, s = math.cos(phi), math.sin(phi)
        end = (obj[0] + c * nom[0] - s * nom[1], obj[1] + s * nom[0] + c * nom[1], obj[2] + float(nom[2]))
        rm = describe(prim, obj, phi, sense, param, model, end)
        pts = [end[:2], rm.approach_pose[:2], rm.start_pose[:2], rm.end_pose[:2]]
        if not all(sc.arena.contains(float(p[0]), float(p[1]), margin) for p in pts):
            continue
        _, bad, length = V.clear_path(car, rm.approach_pose, lim.turning_radius, u_minus_clearance(sc, obj, rm))
        score = 100.0 * bad + math.hypot(end[0], end[1]) + 0.1 * length
        if best is None or score < best[0] - 1e-9:
            best = (score, phi, rm, end)
    return None if best is None else (best[1], best[2], best[3])


def scramble_script(sc: Scenario, car: Pose, obj: Pose, rng: np.random.Generator, script_id: int,
                    lim: FS.CarLimits, cfg: LoopConfig, tries: int = 16) -> S.Script | None:
    """A Dubins drive to a random pose near the car that keeps inside the arena and clear of the object.

    Why: turning and driving lays the passive chain in a new shape, like the dissertation's random
    initial configurations; the primitive's own u- follows from wherever the car ends."""
    half = (sc.arena.size[0] / 2, sc.arena.size[1] / 2)
    clear = V.Clearance(half, margin=0.3, avoid=((obj[0], obj[1], cfg.scramble_clearance),),
                        obstacles=tuple(ob.polygon for ob in sc.arena.obstacles))
    lo, hi = cfg.scramble_distance
    for _ in range(tries):
        d, b, h = rng.uniform(lo, hi), rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi)
        goal = (car[0] + d * math.cos(car[2] + b), car[1] + d * math.sin(car[2] + b), h % TWO_PI)
        if not sc.arena.contains(goal[0], goal[1], cfg.scramble_margin):
            continue
        _, bad, _ = V.clear_path(car, goal, lim.turning_radius, clear)
        if bad > 0:
            continue
        segs, _, _ = FS.approach(car, goal, lim, clear=clear)
        if segs:
            return S.Script(script_id, segs)
    return None


class CalibrationExecutive:
    """Runs calibration runs of one primitive on one car, one `update()` per cycle, never blocking.

    `start_run(index, seed, now)` begins a run; `update` returns the finished `RunRecord` once (else
    None). `fatal` is set when the campaign cannot go on (car not armed, the object not brought back);
    `request` holds the current operator request (object outside the working area), for the shell.
    """

    def __init__(self, scenario: Scenario, fleet: Any, primitive: str, model: Any, *, car: str | None = None,
                 obj: str | None = None, ids: ScriptIds | None = None, limits: FS.CarLimits | None = None,
                 config: LoopConfig | None = None, event: EventSink | None = None) -> None:
        self.sc = scenario
        self.fleet = fleet
        self.model = model
        self.prim = model.primitive(primitive)
        self.primitive = primitive
        self.car = car or scenario.robots[0].id
        self.obj = scenario.object(obj or scenario.objects[0].id)
        self.target_tag = self.obj.tag.id if self.obj.tag else -1
        self.ids = ids or ScriptIds(1)
        self.lim = limits or FS.CarLimits()          # the same limits SingleObjectExecutive uses by default
        self.cfg = config or LoopConfig()
        self.event = event or (lambda *a, **k: None)
        self.state = "arming"
        self.fatal: str | None = None
        self.request: str | None = None
        self.run: RunState | None = None
        self.records: list[RunRecord] = []
        self._arm = Arming({self.car: fleet.links[self.car].session}, self.cfg.arm_timeout)
        self.finished: RunRecord | None = None      # the record of the run that ended last (until start_run)
        self._phase_t0 = 0.0
        self._rng = np.random.default_rng(0)
        self._scramble_job: Job | None = None
        fleet.assign(self.car, target=self.obj.id)

    # ------------------------------------------------------------------------------------------ API
    @property
    def ready(self) -> bool:
        """Armed and waiting for `start_run`."""
        return self.state == "idle"

    # the executive interface (groundstation.runtime.Executive): a runtime runs one calibration run
    @property
    def done(self) -> bool:
        """The current run has its record, or the campaign cannot go on (`fatal`)."""
        return self.finished is not None or self.fatal is not None

    def stop(self, now: float, reason: str) -> None:
        """The runtime stopped every car (a guard or the operator): the campaign cannot go on."""
        if self.fatal is None:
            self.fatal = reason

    def progress_line(self, known: Mapping[str, Pose], ages: Mapping[str, float] | None = None) -> str:
        run = self.run.index if self.run is not None else "-"
        return f"calibration run {run} of {self.primitive} ({self.state})"

    def start_run(self, index: int, seed: int, now: float) -> None:
        if self.state not in ("idle", "arming"):
            raise RuntimeError(f"a run is in progress (state {self.state})")
        self.run = RunState(index=index, seed=seed, t0=now)
        self.finished = None
        self._rng = np.random.default_rng(seed)
        if self.state == "idle":
            self._enter("check", now)

    def update(self, now: float, poses: Mapping[str, Pose], stopped: Mapping[str, bool]) -> RunRecord | None:
        if self.fatal is not None:
            return None
        if self.state == "arming":
            self._arming(now)
            return None
        run = self.run
        if run is None or self.state == "idle":
            return None
        handler = getattr(self, "_st_" + self.state)
        return handler(now, poses, stopped)

    # ------------------------------------------------------------------------------------------ states
    def _enter(self, state: str, now: float) -> None:
        self.state, self._phase_t0 = state, now

    def _arming(self, now: float) -> None:
        armed = self._arm.update(now)
        if armed:
            self.event(now, "armed", car=self.car)
            self._enter("check" if self.run is not None else "idle", now)
        elif armed is False:
            self.fatal = self._arm.error or f"could not arm {self.car}"

    def _st_check(self, now: float, poses: Mapping[str, Pose], stopped: Mapping[str, bool]) -> RunRecord | None:
        """Before a run: the object must be in the working area (a φ must fit) and at rest."""
        assert self.run is not None
        if self.car not in poses or self.obj.id not in poses:
            if now - self._phase_t0 > self.cfg.object_timeout:
                missing = [e for e in (self.car, self.obj.id) if e not in poses]
                self.fatal = f"{', '.join(missing)} not tracked for {self.cfg.object_timeout:.0f} s before run " \
                             f"{self.run.index}: check the camera and the tags"
            return None
        o, c = poses[self.obj.id], poses[self.car]
        fits = self.sc.arena.contains(o[0], o[1], self.cfg.work_margin) and choose_phi(
            self.sc, self.prim, self.model, o, c, steps=self.cfg.phi_steps, margin=self.cfg.end_margin, lim=self.lim,
            param=self.param_for(self.run.index)) is not None
        if not fits:
            if self.request is None:
                self.request = (f"move object {self.obj.id} inside the working area (towards the arena centre, "
                                f"so {self.primitive}'s predicted end stays {self.cfg.end_margin:.2f} m inside "
                                f"the arena); waiting")
                self.event(now, "object_outside", object=self.obj.id, pose=list(o), request=self.request)
            if now - self._phase_t0 > self.cfg.object_timeout:
                self.fatal = (f"object {self.obj.id} not back in the working area within "
                              f"{self.cfg.object_timeout:.0f} s (at {o[0]:.2f}, {o[1]:.2f} m)")
            return None
        if self.request is not None and not stopped.get(self.obj.id, False):
            return None                                   # the operator put it back: wait until it rests
        if self.request is not None:
            self.event(now, "object_back", object=self.obj.id, pose=list(o))
            self.request = None
        if self.cfg.scramble:
            script = scramble_script(self.sc, c, o, self._rng, self.ids(), self.lim, self.cfg)
            if script is not None:
                self._scramble_job = self.fleet.dispatcher.dispatch(self.car, script, label="scramble")
                self.event(now, "scramble", car=self.car, run=self.run.index, script_id=script.script_id,
                           segments=len(script.segments))
                self._enter("scrambling", now)
                return None
        self._enter("settle", now)
        return None

    def _st_scrambling(self, now: float, poses: Mapping[str, Pose], stopped: Mapping[str, bool]) -> RunRecord | None:
        job = self._scramble_job
        assert job is not None and self.run is not None
        if job.state not in ("finished", "failed", "stopped"):
            return None
        self._scramble_job = None
        if job.state != "finished":
            return self._reject(now, f"scramble drive {job.state}: {job.reason}")
        self._enter("settle", now)
        return None

    def _st_settle(self, now: float, poses: Mapping[str, Pose], stopped: Mapping[str, bool]) -> RunRecord | None:
        """Wait for the object to rest, then choose φ, compile as the executive does and dispatch."""
        run = self.run
        assert run is not None
        if self.car not in poses or self.obj.id not in poses:
            if now - self._phase_t0 > self.cfg.settle_timeout + self.cfg.max_gap:
                return self._reject(now, "tracking failure before the run: "
                                         f"{', '.join(e for e in (self.car, self.obj.id) if e not in poses)} not seen")
            return None
        rested = bool(stopped.get(self.obj.id, False)) and bool(stopped.get(self.car, False))
        if not rested and now - self._phase_t0 < self.cfg.settle_timeout:
            return None
        o, c = poses[self.obj.id], poses[self.car]
        run.param = self.param_for(run.index)
        choice = choose_phi(self.sc, self.prim, self.model, o, c, steps=self.cfg.phi_steps,
                            margin=self.cfg.end_margin, lim=self.lim, param=run.param)
        if choice is None:              # the scramble pushed it near a wall: ask again (lab) / reject (hil)
            self._enter("check", now)
            return None
        phi, motion, predicted = choice
        sid = self.ids()
        compiled = compile_motion(self.sc, motion, c, o, sid, self.lim, self.target_tag)
        run.job = self.fleet.dispatcher.dispatch(self.car, compiled.script, label=self.primitive)
        run.phi, run.obj0, run.predicted, run.t_dispatch = phi, o, predicted, now
        run.geometric_s, run.pull_m = self.planned_geometric_time(c, motion.approach_pose, run.param)
        n_pre = len(compiled.script.segments) - len(motion.segments)
        run.u_minus = tuple(S.KINDS.get(sg.kind, str(sg.kind)) for sg in compiled.script.segments[:n_pre])
        run.last = {self.car: (now, c), self.obj.id: (now, o)}
        self.event(now, "dispatch", car=self.car, run=run.index, primitive=self.primitive, phi=phi,
                   script_id=sid, object_before=list(o), car_before=list(c), predicted=list(predicted),
                   segments=len(compiled.script.segments))
        self._enter("running", now)
        return None

    def _st_running(self, now: float, poses: Mapping[str, Pose], stopped: Mapping[str, bool]) -> RunRecord | None:
        run = self.run
        assert run is not None and run.job is not None
        self._track(now, poses)
        job = run.job
        if job.state in ("failed", "stopped"):
            return self._reject(now, f"script {job.state}: {job.reason or 'no reason given'}")
        if job.state == "finished":
            run.script_done_at = now
            self._enter("resting", now)
        elif now - (run.t_dispatch or now) > self.cfg.run_timeout:
            self.fleet.dispatcher.sessions[self.car].abort(now, job.script.script_id)
            return self._reject(now, f"run timeout: the script did not finish within {self.cfg.run_timeout:.0f} s")
        return None

    def _st_resting(self, now: float, poses: Mapping[str, Pose], stopped: Mapping[str, bool]) -> RunRecord | None:
        run = self.run
        assert run is not None
        self._track(now, poses)
        if run.problem:
            return self._reject(now, run.problem)
        if self.car in poses and self.obj.id in poses and stopped.get(self.obj.id) and stopped.get(self.car):
            return self._measure(now, poses)
        if now - self._phase_t0 > self.cfg.rest_timeout:
            return self._reject(now, f"object did not come to rest within {self.cfg.rest_timeout:.0f} s")
        return None

    # ------------------------------------------------------------------------------------------ measuring
    def _track(self, now: float, poses: Mapping[str, Pose]) -> None:
        """Per cycle during a run: tracking gaps, implausible jumps, the unwrapped rotation, the working area."""
        run = self.run
        assert run is not None
        for e in (self.car, self.obj.id):
            t_last, p_last = run.last[e]
            if e not in poses:
                gap = now - t_last
                run.max_gap[e] = max(run.max_gap.get(e, 0.0), gap)
                if gap > self.cfg.max_gap and not run.problem:
                    run.problem = f"tracking failure: {e} not tracked for more than {self.cfg.max_gap:g} s"
                continue
            p = poses[e]
            dt = max(now - t_last, self.cfg.min_dt)
            step = math.hypot(p[0] - p_last[0], p[1] - p_last[1])
            if step > self.cfg.max_speed * dt + self.cfg.jump_slack and not run.problem:
                run.problem = f"tracking failure: {e} jumped {step:.2f} m in {dt:.2f} s"
            dth = wrap(p[2] - p_last[2])
            if e == self.obj.id:
                if abs(dth) > self.cfg.max_turn_step and not run.problem:
                    run.problem = f"tracking failure: {e} heading jumped {dth:.2f} rad in {dt:.2f} s"
                run.rotation += dth
                run.path.append((p[0], p[1]))
                if not self.sc.arena.contains(p[0], p[1], self.cfg.work_margin) and not run.problem:
                    run.problem = f"object left the working area (at {p[0]:.2f}, {p[1]:.2f} m)"
            run.last[e] = (now, p)

    def _measure(self, now: float, poses: Mapping[str, Pose]) -> RunRecord:
        run = self.run
        assert run is not None and run.obj0 is not None
        o1, c1 = poses[self.obj.id], poses[self.car]
        run.obj1 = o1
        if math.hypot(o1[0] - run.obj0[0], o1[1] - run.obj0[1]) < self.cfg.min_move:
            return self._reject(now, "object never moved")
        disp, rel = primitive_frame(run.obj0, run.phi, o1, c1, run.rotation)
        rec = RunRecord(run.index, run.seed, tuple(round(v, 6) for v in disp), tuple(round(v, 6) for v in rel),
                        duration_s=round(now - (run.t_dispatch or now), 3),
                        extra=self._extra(now))
        return self._done(now, rec)

    def planned_geometric_time(self, car: Pose, approach: Pose, param: float) -> tuple[float, float | None]:
        """The part of a primitive's time the planner counts from path lengths at nav speed (rrt node time):
        the shortest Dubins u- from the car to the approach pose plus `extra_init_length` (lead-in, wrap,
        run-up); and U0's planned pull. The fit sets the model's `duration` to what the loop took beyond it
        (calibration/README.md "Primitive time")."""
        rob = self.model.robot
        nav = float(dubins.length(np.asarray(car, float)[None], np.asarray(approach, float)[None],
                                  rob.turning_radius)[0])
        t = (nav + self.prim.extra_init_length()) / rob.nav_speed
        pull = float(self.prim.pull_length(param)) if self.prim.motion == "drag_fine" else None
        return t, pull

    def param_for(self, index: int) -> float:
        """U0 runs cycle through the planned travels `u0_d_cm` (a fit of displacement per cm of d needs
        several); the other primitives have no free parameter."""
        if self.prim.kind != "analytic":
            return 0.0
        ds = self.cfg.u0_d_cm
        lo, hi = self.prim.d_range
        return float(min(max(ds[index % len(ds)] / 100.0, lo), hi))

    def _extra(self, now: float) -> dict[str, Any]:
        run = self.run
        assert run is not None
        d = {"d_cm": round(run.param * 100.0, 4)} if self.prim.kind == "analytic" else {}
        return {**d, "phi": round(run.phi, 6), "object_start": [round(v, 4) for v in run.obj0] if run.obj0 else None,
                "object_end": [round(v, 4) for v in run.obj1] if run.obj1 else None,
                "max_gap_s": {k: round(v, 3) for k, v in run.max_gap.items()}, "u_minus": list(run.u_minus),
                "path_waypoint": (list(wp) if run.obj0 and run.obj1 and (wp := path_waypoint(run.obj0, run.obj1, run.path))
                                  else None),
                "t_dispatch": round(run.t_dispatch, 3) if run.t_dispatch is not None else None,
                **({"geometric_s": round(run.geometric_s, 3)} if run.geometric_s is not None else {}),
                **({"pull_cm": round(run.pull_m * 100.0, 3)} if run.pull_m is not None else {})}

    def _reject(self, now: float, reason: str) -> RunRecord:
        run = self.run
        assert run is not None
        dur = round(now - run.t_dispatch, 3) if run.t_dispatch is not None else None
        return self._done(now, RunRecord(run.index, run.seed, None, ok=False, reason=reason, duration_s=dur,
                                         extra=self._extra(now)))

    def _done(self, now: float, rec: RunRecord) -> RunRecord:
        self.event(now, "calibration_run", run=rec.run_index, ok=rec.ok, reason=rec.reason,
                   displacement=list(rec.displacement) if rec.displacement else None,
                   robot_end=list(rec.robot_end) if rec.robot_end else None)
        self.records.append(rec)
        self.finished = rec
        self.run = None
        self._enter("idle", now)
        return rec

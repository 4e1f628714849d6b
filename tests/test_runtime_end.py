"""The runtime's two issue-30 rules, with fakes: poses reach the cars up to `forward_for` old while the
executive acts only on `fresh_for`; a run the executive ends without its task disarms every car."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

from groundstation.runtime.guards import GuardConfig, Guards
from groundstation.runtime.loop import LoopConfig, Runtime
from groundstation.runtime.poses import PoseSample


class Clock:
    label = "sim"

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def advance(self, dt: float) -> float:
        self.t += dt
        return self.t


class Op:
    def __init__(self) -> None:
        self.done, self.ok = True, True


class Fleet:
    def __init__(self) -> None:
        self.links = {c: SimpleNamespace(session=SimpleNamespace(lost=False)) for c in ("r1", "r2")}
        self.seen: dict[str, float] = {}
        self.fed: list[dict[str, Any]] = []
        self.disarmed: list[str] = []

    def feed_poses(self, now: float, poses: dict, stopped: dict, captured: Any = None) -> None:
        self.fed.append(dict(poses))
        for k, t in (captured or {}).items():
            self.seen[k] = t

    def poll(self, now: float) -> None:
        pass

    def disarm_all(self, now: float, reason: str) -> dict[str, Op]:
        self.disarmed.append(reason)
        return {c: Op() for c in self.links}

    def interrupt(self, now: float, reason: str) -> dict[str, Op]:
        return {c: Op() for c in self.links}


class Lagging:
    """Every entity tracked 0.35 s behind the clock (a tracker behind the camera)."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock

    def read(self, now: float) -> PoseSample:
        t = now - 0.35
        return PoseSample({"r1": (0.0, 0.0, 0.0), "r2": (1.0, 0.0, 0.0)}, {}, {"r1": t, "r2": t}, True)

    def close(self) -> None:
        pass


class Executive:
    def __init__(self, fail_at: int) -> None:
        self.out = SimpleNamespace(done=False, success=False, reason="")
        self.seen: list[dict] = []
        self.fail_at = fail_at

    @property
    def done(self) -> bool:
        return self.out.done

    def update(self, now: float, poses: dict, stopped: dict) -> Any:
        self.seen.append(dict(poses))
        if len(self.seen) >= self.fail_at:
            self.out.done, self.out.reason = True, "r2 breached the geofence and bringing it back inside failed"
        return self.out

    def stop(self, now: float, reason: str) -> None:
        self.out.done, self.out.reason = True, reason

    def progress_line(self, known: Any, ages: Any = None) -> str:
        return ""


def test_stale_for_the_plan_but_forwarded_to_the_cars_and_a_failed_run_disarms():
    clock = Clock()
    fleet, ex = Fleet(), Executive(fail_at=80)
    rt = Runtime(fleet, ex, clock, Lagging(clock), Guards(["r1", "r2"], GuardConfig()),
                 config=LoopConfig(progress_every=0))
    end = rt.run()
    assert all(p == {} for p in ex.seen)                          # 0.35 s > fresh_for: not acted on ...
    fed = [i for i, p in enumerate(fleet.fed) if p]
    assert fed and all(set(fleet.fed[i]) == {"r1", "r2"} for i in fed)     # ... but fed to the cars as a
    assert fed[0] == 0 and all(b - a in (25, 26) for a, b in zip(fed, fed[1:], strict=False))   # lifeline: every 0.5 s
    assert fleet.disarmed == [ex.out.reason]                       # the executive's own end: every car disarmed
    assert end.kind == "done" and end.acked == {"r1": True, "r2": True} and end.reason == ex.out.reason


def test_a_successful_run_disarms_nothing():
    clock = Clock()
    fleet, ex = Fleet(), Executive(fail_at=3)
    orig = ex.update

    def ok(now: float, poses: dict, stopped: dict) -> Any:
        out = orig(now, poses, stopped)
        out.success = out.done
        return out

    ex.update = ok
    end = Runtime(fleet, ex, clock, Lagging(clock), Guards(["r1", "r2"], GuardConfig()),
                  config=LoopConfig(progress_every=0)).run()
    assert fleet.disarmed == [] and end.acked == {}

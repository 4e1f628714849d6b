"""The preflight checklist: named checks, each passed or failed with the measured value and the fix.

Why: ArduPilot refuses to arm until its pre-arm checks pass and names the one that failed;
QGroundControl shows them as a list. Each check here has a stable name (what `--skip-check NAME`
takes), a subject (the camera, a car, an object, the disk) and, when it fails, a fix an operator
can act on. Skipping is by name, one check at a time, never all at once.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

from groundstation.errors import BadInput

# name -> what it checks (`tailbot preflight --help` and README list them in this order)
CHECKS: dict[str, str] = {
    "camera": "the camera opens and delivers frames",
    "frame_rate": "the camera delivers frames at its rate (at least the control loop's minimum)",
    "calibration": "the camera calibration matches the frame size",
    "markers": "every floor marker is seen",
    "arena_fit": "the arena fit from the markers has a small reprojection error",
    "seen": "every car and task object is tracked now",
    "in_arena": "every car and task object lies inside the arena",
    "overlap": "no car or object overlaps another body or an obstacle",
    "link": "each car answers on its link",
    "build": "each car runs firmware built from this tree (version, dialect and sources)",
    "signing": "each car's signing state is what the run expects",
    "params": "each car's parameters suit the scenario and the run",
    "estop": "no car has a latched emergency stop",
    "hall": "each car's tail-end hall sensor reads free (no tail docked or hooked at the start)",
    "timesync": "each car's clock syncs (TIMESYNC round trip under the limit)",
    "disk": "there is disk space for the run's records",
}
# without these nothing else can be measured (and `tailbot run` could not drive the cars)
NOT_SKIPPABLE = frozenset({"camera", "link"})

PASS, FAIL, SKIPPED = "pass", "fail", "skipped"


@dataclass(frozen=True)
class Result:
    """One check on one subject. `measured` is what was seen, `limit` what was expected."""

    name: str
    subject: str
    status: str
    measured: str
    limit: str = ""
    fix: str = ""

    @property
    def failed(self) -> bool:
        return self.status == FAIL


def ok(name: str, subject: str, measured: str, limit: str = "") -> Result:
    return Result(name, subject, PASS, measured, limit)


def bad(name: str, subject: str, measured: str, limit: str, fix: str) -> Result:
    return Result(name, subject, FAIL, measured, limit, fix)


def check(name: str, subject: str, passed: bool, measured: str, limit: str, fix: str) -> Result:
    return ok(name, subject, measured, limit) if passed else bad(name, subject, measured, limit, fix)


def parse_skips(names: Iterable[str]) -> frozenset[str]:
    """`--skip-check NAME` values (BadInput for an unknown name, "all", or a check that cannot be skipped)."""
    out = set()
    for n in names:
        if n not in CHECKS:
            raise BadInput(f"--skip-check {n!r}: no such check; name one of {', '.join(CHECKS)} (one per "
                           "--skip-check, never all at once)")
        if n in NOT_SKIPPABLE:
            raise BadInput(f"--skip-check {n}: this check cannot be skipped (nothing else can be measured "
                           "without it); fix the camera or the car's link")
        out.add(n)
    return frozenset(out)


@dataclass(frozen=True)
class Checklist:
    results: tuple[Result, ...]
    time_s: float = 0.0

    @classmethod
    def of(cls, results: Sequence[Result], skips: frozenset[str] = frozenset(), time_s: float = 0.0) -> Checklist:
        """Ordered as CHECKS; a skipped check keeps its measurement but no longer blocks arming."""
        order = {n: i for i, n in enumerate(CHECKS)}
        rs = sorted(results, key=lambda r: order.get(r.name, len(order)))
        return cls(tuple(replace(r, status=SKIPPED) if r.name in skips and r.failed else r for r in rs),
                   round(time_s, 3))

    @property
    def passed(self) -> bool:
        return not any(r.failed for r in self.results)

    @property
    def failures(self) -> list[Result]:
        return [r for r in self.results if r.failed]

    def failed_names(self) -> list[str]:
        return sorted({r.name for r in self.failures}, key=list(CHECKS).index)

    def reason(self) -> str:
        """One line for the run's summary: which checks failed on what, and the first fix."""
        f = self.failures
        if not f:
            return "preflight passed"
        head = "; ".join(f"{r.name} {r.subject}: {r.measured}" for r in f[:4]) + ("; ..." if len(f) > 4 else "")
        return (f"preflight failed ({', '.join(self.failed_names())}) - {head}. Fix: {f[0].fix} "
                "(or --skip-check NAME for one check, after checking it is safe)")

    def to_json(self) -> dict[str, Any]:
        return {"passed": self.passed, "failed": self.failed_names(),
                "skipped": sorted({r.name for r in self.results if r.status == SKIPPED}),
                "time_s": self.time_s, "checks": [asdict(r) for r in self.results]}

    def lines(self) -> list[str]:
        """The checklist for stderr, one line per check, the fix under each failure."""
        mark = {PASS: "PASS", FAIL: "FAIL", SKIPPED: "SKIP"}
        out = []
        for r in self.results:
            lim = f" (limit {r.limit})" if r.limit else ""
            out.append(f"  [{mark[r.status]}] {r.name:<11} {r.subject:<7} {r.measured}{lim}")
            if r.status != PASS and r.fix:
                out.append(f"         fix: {r.fix}")
        verdict = "passed" if self.passed else f"FAILED: {', '.join(self.failed_names())}"
        out.append(f"preflight {verdict} in {self.time_s:.1f} s")
        return out

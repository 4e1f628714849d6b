"""The preflight's limits, each with the reason for its value.

Why one table: the checks are pure functions of what was measured and these numbers, so a test can
prove each limit and an operator can read why a value fails (ArduPilot's pre-arm checks likewise
compare against documented parameters, not constants buried in code).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Limits:
    window: float = 1.5              # s of camera frames and car answers a preflight looks at
    timeout: float = 4.0             # s at most for every car's answers (parameters, version, TIMESYNC)
    min_fps: float = 5.0             # Hz: the loop acts only on poses fresher than 0.25 s (LoopConfig.fresh_for)
    declared_fps: float | None = None  # Hz: the camera's nominal rate (--camera-fps), when the operator gives it
    rate_fraction: float = 0.7       # ... of which at least this share must arrive
    max_rms_px: float = 1.5          # px: the arena fit's reprojection error (sub-pixel corners give ~0.3)
    seen_max_age: float = 0.5        # s: a car or object tracked this recently counts as seen now
    edge_tolerance: float = 0.02     # m: tracking noise allowed at the arena edge and between bodies
    tail_tolerance: float = 0.01     # m: TAIL_LEN against the scenario's tail length
    max_rtt: float = 0.5             # s: TIMESYNC round trip: one way (half) within the loop's 0.25 s pose freshness
    timesync_samples: int = 3        # TIMESYNC answers wanted per car (the median is judged)
    disk_base: int = 50_000_000      # bytes: a run folder's fixed part (report PNG, plan, margin)
    disk_per_car_s: int = 10_000     # bytes per car and second of the time budget (tlog + events, ~2x measured)

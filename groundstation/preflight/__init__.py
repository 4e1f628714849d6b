"""Preflight: the checks a lab run passes before it arms anything (ArduPilot's pre-arm checks).

`checklist` (names, results, the checklist), `camera` and `cars` (pure checks over what was
measured), `limits` (the numbers and why), `runner` (the thin shell that gathers the measurements
over the fleet's links and the camera). Used by `tailbot preflight` and by `tailbot run` before it
builds the executive.
"""

from groundstation.preflight.checklist import CHECKS, NOT_SKIPPABLE, Checklist, Result, parse_skips
from groundstation.preflight.limits import Limits
from groundstation.preflight.runner import FrameMeter, preflight, run_plan, wait_heard

__all__ = ["CHECKS", "NOT_SKIPPABLE", "Checklist", "FrameMeter", "Limits", "Result", "parse_skips", "preflight",
           "run_plan", "wait_heard"]

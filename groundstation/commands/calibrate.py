"""`tailbot calibrate camera|arena|primitives|tail|compare|identify`: calibration front doors, one module each."""

from __future__ import annotations

import argparse

from groundstation.commands import add_group

CALIBRATORS = ["calibration.camera", "calibration.arena", "calibration.primitives_cli", "calibration.tail",
               "calibration.compare", "calibration.identify"]


def register(sub: argparse._SubParsersAction) -> None:
    add_group(sub, "calibrate", "calibrate the camera, the arena frame and the motion models", CALIBRATORS)

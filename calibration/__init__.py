"""Calibration: camera intrinsics, arena survey, primitive-model learning, tail capacity."""

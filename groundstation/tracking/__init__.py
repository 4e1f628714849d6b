"""Overhead tracking: camera sources, AprilTag detection, arena geometry and per-entity filters.

See README.md in this folder for the API the fleet and HIL layers use.
"""

from groundstation.tracking.camera_model import (
    CameraModel,
    default_model,
    load_calibration,
    make_model,
    model_for,
    write_calibration,
)
from groundstation.tracking.detect import BACKENDS, Detection, make_detector
from groundstation.tracking.filter import FilterConfig
from groundstation.tracking.sources import (
    CameraError,
    Frame,
    ImageFolderSource,
    SourceStalled,
    VideoCaptureSource,
    VirtualSource,
    open_source,
)
from groundstation.tracking.tracker import DEFAULT_BACKEND, EntityState, Tracker, TrackState

__all__ = [
    "BACKENDS", "DEFAULT_BACKEND", "CameraError", "CameraModel", "Detection", "EntityState", "FilterConfig",
    "Frame", "ImageFolderSource", "SourceStalled", "TrackState", "Tracker", "VideoCaptureSource",
    "VirtualSource", "default_model", "load_calibration", "make_detector", "make_model", "model_for",
    "open_source", "write_calibration",
]

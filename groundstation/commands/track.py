"""`tailbot track`: run the overhead tracker on a camera, video or image folder (docs/cli.md)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from groundstation import cli_args as ca


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("track", help="track tagged robots and objects in camera frames (JSON lines with --json)",
                       description="Track the scenario's tagged robots and objects. SRC is a camera index, "
                                   "a video file, an image folder (frames in name order) or a stream URL.")
    p.add_argument("--source", required=True, metavar="SRC", type=ca.frame_source, help="camera index, video file, image folder or URL")
    p.add_argument("--scenario", required=True, metavar="SCENARIO", help="scenario TOML file or shipped name")
    p.add_argument("--json", action="store_true", help="one JSON line per frame on stdout")
    p.add_argument("--backend", choices=("aruco", "apriltag"), default=None,
                   help="tag detector (default: aruco = cv2.aruco; apriltag = pyapriltags)")
    p.add_argument("--calibration", metavar="YAML", type=ca.existing_file, help="camera calibration file (overrides the scenario's)")
    p.add_argument("--annotate", metavar="OUT", type=_annotate_target, help="write annotated frames: a .mp4/.avi video, a .png (last "
                   "frame) or a folder of PNGs")
    p.add_argument("--fps", type=ca.positive, default=30.0, help="frame rate of an image folder without timestamps.txt")
    p.add_argument("--max-frames", type=ca.non_negative_int, default=0, help="stop after N frames (0: until the source ends)")
    p.add_argument("--no-roi", action="store_true", help="full-frame detection on every frame")
    p.set_defaults(func=run)


def _annotate_target(text: str) -> str:
    """--annotate: a video or PNG file (its folder must exist) or a folder of PNGs (new or empty)."""
    if Path(text).suffix:
        return ca.output_file(text)
    return text if Path(text).is_dir() else ca.output_dir(text)


def run(args: argparse.Namespace) -> int:
    from groundstation.errors import BadInput
    from groundstation.scenario import load_scenario
    from groundstation.tracking import DEFAULT_BACKEND, Tracker, load_calibration, model_for, open_source
    from groundstation.tracking.annotate import AnnotationWriter, annotate

    if args.max_frames < 0:
        raise BadInput(f"--max-frames must be >= 0, got {args.max_frames}")
    scenario = load_scenario(args.scenario)
    model = load_calibration(args.calibration) if args.calibration else model_for(scenario)
    tracker = Tracker(scenario, model, backend=args.backend or DEFAULT_BACKEND, roi=not args.no_roi)
    source = open_source(args.source, fps=args.fps)
    writer = AnnotationWriter(args.annotate, fps=args.fps) if args.annotate else None
    n = 0
    try:
        while args.max_frames == 0 or n < args.max_frames:
            frame = source.read()
            if frame is None:
                break
            state = tracker.update(frame.image, frame.t)
            if args.json:
                print(json.dumps(state.to_json()), flush=True)
            else:
                ents = "  ".join(f"{k}=({p[0]:+.3f},{p[1]:+.3f},{p[2]:+.3f})" for k, p in state.poses().items())
                print(f"frame {state.frame} t={state.t:.3f}  {ents or '(no entities)'}", flush=True)
            if writer is not None:
                writer.write(annotate(frame.image, state, tracker))
            n += 1
    finally:
        source.close()
        if writer is not None:
            writer.close()
    print(f"tailbot track: {n} frames from {args.source}", file=sys.stderr)
    if n == 0:
        raise BadInput(f"source {args.source!r} delivered no frames")
    return 0

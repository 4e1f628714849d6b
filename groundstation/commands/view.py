"""`tailbot view RUN_DIR [--port P] [--export FILE.mp4|FILE.mcap]`: replay a run folder in the live page.

The same page as `--view`, fed from the folder's records (a finished or a killed run), with a time
slider, play/pause and speed; nothing runs but the web server. `--export` writes a top-down video
or a Foxglove MCAP instead, for sharing.
"""

from __future__ import annotations

import argparse
import sys
import threading

from groundstation.errors import BadInput


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="replay a run folder in the browser (or export it as a video)",
                       description="Serve the live view's page replaying RUN_DIR's records (slider, play/pause, "
                       "speed); the URL is printed on stderr. Ctrl-C ends it.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a folder written by `tailbot sim` or `tailbot run`")
    p.add_argument("--port", type=int, default=8765, help="HTTP port (default 8765; 0 = any free port)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--export", default=None, metavar="FILE.mp4|FILE.mcap",
                   help="write a top-down video (.mp4) or a Foxglove MCAP (.mcap) of the run instead of serving the page")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from groundstation.view.replay import load_run

    if not 0 <= args.port <= 65535:
        raise BadInput(f"--port {args.port} is not a TCP port (0-65535)")
    scene, doc = load_run(args.run_dir)
    if args.export is not None:
        return _export(scene, doc, args.export)
    from groundstation.view.server import ViewServer

    server = ViewServer(scene, replay=doc, host=args.host, port=args.port).start()
    print(f"tailbot view: replaying {args.run_dir} ({len(doc['frames'])} pose records, {doc['ended']['kind']}) "
          f"at {server.url} - Ctrl-C to stop", file=sys.stderr, flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    return 0


def _export(scene: dict, doc: dict, path: str) -> int:
    low = path.lower()
    if low.endswith(".mp4"):
        from groundstation.view.video import write_video

        n = write_video(scene, doc, path)
        print(f"tailbot view: wrote {path} ({n} frames)", file=sys.stderr)
        return 0
    if low.endswith(".mcap"):
        from groundstation.view.mcap_export import export_mcap

        counts = export_mcap(scene, doc, path)
        print(f"tailbot view: wrote {path} ({sum(counts.values())} messages on {len(counts)} topics)", file=sys.stderr)
        return 0
    raise BadInput(f"--export {path}: unknown format; give a file ending in .mp4 or .mcap")

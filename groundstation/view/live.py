"""`--view [PORT]`: serve the live page of a running `Runtime` and take its stop buttons.

Why the token: anyone on the network who can open the page must not be able to stop (or worse) a
lab's cars; the terminal prints the page URL with a fresh per-run token, and a page opened without
it is read-only. The server binds 127.0.0.1 unless `--view-host` says otherwise.
"""

from __future__ import annotations

import secrets
import sys
from typing import Any

from groundstation.runtime.loop import StopRequests
from groundstation.view.options import ViewOptions
from groundstation.view.publisher import EventTap, Publisher
from groundstation.view.server import ViewServer
from groundstation.view.state import StateBuilder, Truth


class LiveView:
    """Page server + publisher + stop requests of one run; `attach` it to the Runtime once built."""

    def __init__(self, scene: dict[str, Any], opts: ViewOptions, who: str) -> None:
        self.opts = opts
        self.who = who
        self.token = secrets.token_urlsafe(16)
        self.pub = Publisher(opts.hz)
        self.stops = StopRequests()          # requests made before the Runtime exists are kept
        self.server = ViewServer(scene, publisher=self.pub, token=self.token, on_stop=self.stops.request,
                                 host=opts.host, port=opts.port)
        self.builder = StateBuilder()
        self.runtime: Any = None

    def start(self) -> LiveView:
        self.server.start()
        print(f"{self.who}: live view at {self.server.control_url()} "
              f"(read-only without the token: {self.server.url})", file=sys.stderr, flush=True)
        return self

    def tap(self, recorder: Any) -> EventTap:
        """Wrap the run's recorder so every event also reaches the page's log."""
        return EventTap(recorder, self.pub)

    def attach(self, runtime: Any, truth: Truth | None = None) -> None:
        self.runtime = runtime
        self.builder.truth = truth
        runtime.stop_requests = self.stops
        runtime.observers.append(self.observe)

    def camera(self, poses: Any) -> None:
        """Serve the pose source's newest tracked frame with its detections drawn (`/api/frame.jpg`)."""
        if not hasattr(poses, "last_image"):
            return

        def jpeg() -> bytes | None:
            image, state = poses.last_image, poses.last_state
            if image is None:
                return None
            import cv2

            try:
                from groundstation.tracking.annotate import annotate

                image = annotate(image, state, poses.tracker) if state is not None else image
            except Exception:  # noqa: BLE001 - the loop may be mid-update; the raw frame will do
                pass
            ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 80])
            return bytes(buf) if ok else None

        self.server.frame = jpeg

    def observe(self, runtime: Any, now: float) -> None:
        """The Runtime observer: at most `hz` snapshots a second, never waiting for a page."""
        self.pub.offer(lambda: self.builder.build(runtime, now), force=runtime.end is not None)

    def observe_world(self, orch: Any) -> None:
        """`tailbot sim serve` has no ground-station loop: the page shows the HIL's physics truth."""
        if self.builder.truth is None:
            from groundstation.view.state import hil_truth

            self.builder.truth = hil_truth(orch)
        truth = self.builder.truth

        def build() -> dict[str, Any]:
            tr = truth()
            t = round(orch.clock.now(), 4)
            return {"t": t, "poses": tr["poses"], "captured": {e: t for e in tr["poses"]}, "truth": tr,
                    "cars": {}, "executive": "sim serve: physics truth (no ground station runs here)",
                    "ended": None}
        self.pub.offer(build)

    def close(self) -> None:
        """A last snapshot (how the run ended), a moment for open pages to get it, then stop serving."""
        rt = self.runtime
        if rt is not None:
            self.pub.offer(lambda: self.builder.build(rt, rt.clock.now()), force=True)
            self.server.flush(1.0)
        self.server.close()

"""The virtual camera as a network stream: MJPEG over HTTP, as many IP cameras serve it.

Why: `tailbot run --source URL` must open the HIL's camera through the same code as a real IP
camera (OpenCV's VideoCapture reads `multipart/x-mixed-replace` JPEG streams), so the lab path is
what CI exercises. One thread per client; each client gets the newest frame only (a slow client
skips frames, it never slows the simulation).
"""

from __future__ import annotations

import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import cv2
import numpy as np

BOUNDARY = "tailbotframe"
STREAM_PATH = "/camera.mjpg"
SNAPSHOT_PATH = "/snapshot.jpg"


class FrameHub:
    """The newest JPEG and a condition clients wait on."""

    def __init__(self, quality: int = 90) -> None:
        self.quality = quality
        self._cv = threading.Condition()
        self._jpeg: bytes | None = None
        self._seq = 0
        self.closed = False

    def publish(self, image: np.ndarray) -> None:
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            return
        with self._cv:
            self._jpeg, self._seq = buf.tobytes(), self._seq + 1
            self._cv.notify_all()

    def wait(self, after: int, timeout: float) -> tuple[int, bytes | None]:
        with self._cv:
            self._cv.wait_for(lambda: self._seq > after or self.closed, timeout=timeout)
            return self._seq, self._jpeg

    def close(self) -> None:
        with self._cv:
            self.closed = True
            self._cv.notify_all()


def _handler(hub: FrameHub) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - quiet server
            pass

        def do_GET(self) -> None:  # noqa: N802 - http.server's name
            if self.path == SNAPSHOT_PATH:
                _, jpeg = hub.wait(0, 5.0)
                if jpeg is None:
                    self.send_error(503, "no frame yet")
                    return
                self.send_response(200)
                self.send_header("Content-Type", "image/jpeg")
                self.send_header("Content-Length", str(len(jpeg)))
                self.end_headers()
                self.wfile.write(jpeg)
                return
            if self.path != STREAM_PATH:
                self.send_error(404, f"the camera is at {STREAM_PATH}")
                return
            self.send_response(200)
            self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
            self.send_header("Cache-Control", "no-cache")
            self.end_headers()
            seq = 0
            try:
                while not hub.closed:
                    new, jpeg = hub.wait(seq, 1.0)
                    if new == seq or jpeg is None:
                        continue              # no new frame (a camera dropout): send nothing, as a dead camera
                    seq = new
                    self.wfile.write(f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}"
                                     "\r\n\r\n".encode() + jpeg + b"\r\n")
                    self.wfile.flush()
            except (BrokenPipeError, ConnectionResetError):
                pass

    return Handler


class MjpegServer:
    """Serve `hub` on host:port in a thread; `url` is what `tailbot run --source` takes."""

    def __init__(self, hub: FrameHub, host: str = "127.0.0.1", port: int = 0) -> None:
        self.hub = hub
        self.httpd = ThreadingHTTPServer((host, port), _handler(hub))
        self.httpd.daemon_threads = True
        self.host, self.port = self.httpd.server_address[0], self.httpd.server_address[1]
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="tailbot-mjpeg", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}{STREAM_PATH}"

    def close(self) -> None:
        self.hub.close()
        self.httpd.shutdown()
        self.httpd.server_close()

"""The view's web server: the static page, the scene, and a WebSocket per open page (aiohttp).

Why its own thread and event loop: the control loop is synchronous and must never wait on a
socket. The loop hands snapshots to a `Publisher`; this thread sends each page only the newest
one, so a slow or stalled page (its socket buffer full) holds up nothing but its own sender task.
Control (the stop buttons) needs the run's token: a page opened without it is read-only and the
server refuses its stop messages.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import threading
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

from groundstation.errors import BadInput
from groundstation.view.publisher import Publisher

STATIC = Path(__file__).with_name("static")
PUMP = 0.05                         # s between the server's takes from the publisher (20 Hz)
SHUTDOWN_S = 2.0                    # s a closing page or request may take when the server stops (Ctrl-C, end of run)
StopHandler = Callable[[str | None, str], None]
FrameProvider = Callable[[], bytes | None]


def _dumps(doc: Any) -> str:
    return json.dumps(doc, separators=(",", ":"))


class _Client:
    """One open page: the newest snapshot not yet sent (older ones are overwritten) and its events."""

    def __init__(self, ws: web.WebSocketResponse, control: bool) -> None:
        self.ws = ws
        self.control = control
        self.state: str | None = None
        self.events: deque[str] = deque(maxlen=256)
        self.ready = asyncio.Event()
        self.sent_seq = 0
        self.pending_seq = 0


class ViewServer:
    """Serves the page for a live run (`publisher`, `on_stop`) or a replay (`replay` document)."""

    def __init__(self, scene: dict[str, Any], *, publisher: Publisher | None = None, token: str | None = None,
                 on_stop: StopHandler | None = None, replay: dict[str, Any] | None = None,
                 host: str = "127.0.0.1", port: int = 0) -> None:
        self.scene = scene
        self.frame: FrameProvider | None = None     # the latest camera frame as JPEG, drawn on request
        self.pub = publisher
        self.token = token
        self.on_stop = on_stop
        self.replay = replay
        self.host, self.port = host, port
        self.clients: set[_Client] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._thread: threading.Thread | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._stopping: asyncio.Event | None = None

    # ------------------------------------------------------------------------------------- lifecycle
    def start(self) -> ViewServer:
        self._thread = threading.Thread(target=self._main, name="tailbot-view", daemon=True)
        self._thread.start()
        self._started.wait(10.0)
        if self._error is not None:
            err = self._error
            raise BadInput(f"cannot serve the view on {self.host}:{self.port}: "
                           f"{getattr(err, 'strerror', None) or err}; choose another --view port") from None
        return self

    @property
    def url(self) -> str:
        host = self.host if self.host not in ("0.0.0.0", "::", "") else "127.0.0.1"
        return f"http://{host}:{self.port}/"

    def control_url(self) -> str:
        return f"{self.url}?token={self.token}" if self.token else self.url

    def flush(self, timeout: float = 1.0) -> None:
        """Wait (up to `timeout` s) until every open page was sent the newest snapshot."""
        if self._loop is None or self.pub is None:
            return
        import time

        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(c.sent_seq >= self.pub.seq for c in list(self.clients)):
                return
            time.sleep(0.02)

    def close(self) -> None:
        loop = self._loop
        if loop is not None and self._stopping is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self._stopping.set)
        if self._thread is not None:
            self._thread.join(5.0)

    def _main(self) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(self._serve())
        except BaseException as exc:  # noqa: BLE001 - reported to start() or dropped at shutdown
            self._error = exc
            self._started.set()
        finally:
            loop.close()

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stopping = asyncio.Event()
        app = web.Application()
        app.router.add_get("/", self._index)
        app.router.add_get("/api/scene", self._scene)
        app.router.add_get("/api/replay", self._replay)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/api/frame.jpg", self._frame)
        app.router.add_static("/static/", STATIC)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False, shutdown_timeout=SHUTDOWN_S)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        addresses = self._runner.addresses      # (host, port, ...) per bound socket: port 0 -> the real one
        if addresses:
            self.port = addresses[0][1]
        self._started.set()
        pump = asyncio.ensure_future(self._pump()) if self.pub is not None else None
        await self._stopping.wait()
        if pump is not None:
            pump.cancel()
        # bounded: a page that does not answer the close handshake (a loaded machine's browser) would hold
        # each close for aiohttp's 10 s and the runner's cleanup for its 60 s shutdown timeout, and `tailbot
        # view` did not end within 20 s of Ctrl-C in a CI run
        for c in list(self.clients):
            try:
                await asyncio.wait_for(c.ws.close(), SHUTDOWN_S)
            except (asyncio.TimeoutError, ConnectionError, RuntimeError):
                pass
        await self._runner.cleanup()

    # ------------------------------------------------------------------------------------- handlers
    async def _index(self, request: web.Request) -> web.StreamResponse:
        return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def _scene(self, request: web.Request) -> web.Response:
        return web.json_response({"mode": "replay" if self.replay is not None else "live", "scene": self.scene,
                                  "control": self._authorised(request.query.get("token"))}, dumps=_dumps)

    async def _replay(self, request: web.Request) -> web.Response:
        if self.replay is None:
            raise web.HTTPNotFound(text="this is a live run: its state comes over /ws")
        return web.json_response(self.replay, dumps=_dumps)

    async def _frame(self, request: web.Request) -> web.Response:
        if self.frame is None:
            raise web.HTTPNotFound(text="no camera in this run")
        jpeg = self.frame()
        if jpeg is None:
            raise web.HTTPServiceUnavailable(text="no frame tracked yet")
        return web.Response(body=jpeg, content_type="image/jpeg", headers={"Cache-Control": "no-store"})

    def _authorised(self, token: str | None) -> bool:
        return bool(self.token) and token is not None and hmac.compare_digest(token, self.token or "")

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=20.0, max_msg_size=1 << 16)
        await ws.prepare(request)
        client = _Client(ws, self._authorised(request.query.get("token")))
        await ws.send_str(_dumps({"type": "hello", "control": client.control,
                                  "mode": "replay" if self.replay is not None else "live"}))
        if self.pub is not None:
            backlog = self.pub.backlog()
            if backlog:
                await ws.send_str(_dumps({"type": "events", "events": backlog}))
            last = self._last_state
            if last is not None:
                client.state, client.pending_seq = last
                client.ready.set()
        self.clients.add(client)
        sender = asyncio.ensure_future(self._sender(client))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    await self._command(client, msg.data)
                elif msg.type in (WSMsgType.ERROR, WSMsgType.CLOSE):
                    break
        finally:
            self.clients.discard(client)
            sender.cancel()
        return ws

    async def _command(self, client: _Client, text: str) -> None:
        try:
            msg = json.loads(text)
        except ValueError:
            return
        if not isinstance(msg, dict) or msg.get("type") != "stop":
            return
        car = msg.get("car")
        if not client.control or self.on_stop is None:
            why = ("read-only page: open the URL with the token the terminal printed to use the stop buttons"
                   if self.on_stop is not None else "a replay has nothing to stop")
            await client.ws.send_str(_dumps({"type": "refused", "reason": why}))
            return
        reason = f"emergency stop of {car} from the live view" if car else "stop all from the live view"
        self.on_stop(car if isinstance(car, str) and car else None, reason)
        await client.ws.send_str(_dumps({"type": "stop_requested", "car": car}))

    # ------------------------------------------------------------------------------------- pushing
    _last_state: tuple[str, int] | None = None

    async def _pump(self) -> None:
        """Take from the publisher every PUMP s. Why polling: the control loop then makes no system
        call and hands the interpreter to no other thread when it publishes (no wake-up pipe)."""
        while True:
            await asyncio.sleep(PUMP)
            self._dispatch()

    def _dispatch(self) -> None:
        if self.pub is None:
            return
        state, events = self.pub.take()
        ev_text = _dumps({"type": "events", "events": events}) if events else None
        st_text = _dumps({"type": "state", "state": state}) if state is not None else None
        if st_text is not None and state is not None:
            self._last_state = (st_text, int(state.get("seq", 0)))
        for c in self.clients:
            if ev_text is not None:
                c.events.append(ev_text)
            if st_text is not None and state is not None:
                c.state, c.pending_seq = st_text, int(state.get("seq", 0))   # an unsent older one is dropped
            c.ready.set()

    async def _sender(self, c: _Client) -> None:
        try:
            while not c.ws.closed:
                await c.ready.wait()
                c.ready.clear()
                while c.events:
                    await c.ws.send_str(c.events.popleft())
                if c.state is not None:
                    text, seq, c.state = c.state, c.pending_seq, None
                    await c.ws.send_str(text)
                    c.sent_seq = seq
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            pass

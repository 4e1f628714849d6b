"""The view's publisher and server without a browser: drop-oldest hand-over, token-guarded control,
a stalled page that costs the loop nothing, replay documents and bad input."""

from __future__ import annotations

import asyncio
import base64
import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from groundstation.fleet.records import RunRecorder
from groundstation.view.publisher import EventTap, Publisher
from groundstation.view.replay import load_run
from groundstation.view.server import ViewServer

ROOT = Path(__file__).resolve().parents[2]
SCENE = {"name": "t", "arena": {"size": [4.0, 3.0], "obstacles": []}, "goals": [], "markers": [],
         "cars": [{"id": "r1", "pose": [0, 0, 0], "tail": 0.7}], "objects": []}


def test_publisher_keeps_only_the_newest_snapshots_and_every_event():
    pub = Publisher(hz=0, depth=3)
    for i in range(10):
        assert pub.offer(lambda i=i: {"i": i})
    pub.event({"t": 1.0, "kind": "fault"})
    state, events = pub.take()
    assert state is not None and state["i"] == 9 and state["seq"] == 10
    assert pub.dropped == 7 and events == [{"t": 1.0, "kind": "fault"}]
    assert pub.take() == (None, [])


def test_publisher_rate_limit_builds_nothing_between_periods():
    pub = Publisher(hz=10)
    built = []
    assert pub.offer(lambda: built.append(1) or {})
    assert not pub.offer(lambda: built.append(2) or {})        # due again only 0.1 s later
    assert built == [1]
    assert pub.offer(lambda: {}, force=True)


def test_event_tap_records_and_forwards(tmp_path):
    pub = Publisher()
    (tmp_path / "r").mkdir()
    with RunRecorder(tmp_path / "r") as rec0:
        tap = EventTap(rec0, pub)
        tap.event(0.5, "fault", car="r1", code=4)
        tap.event(0.6, "poses", entities={})                 # per-cycle: the snapshot carries it
    lines = (tmp_path / "r" / "events.jsonl").read_text().splitlines()
    assert [json.loads(x)["kind"] for x in lines] == ["fault", "poses"]
    assert [e["kind"] for e in pub.take()[1]] == ["fault"]


def _ws_client(url: str, token: str | None, send: dict | None, want: int, until=None) -> list[dict]:
    import aiohttp

    async def go() -> list[dict]:
        got: list[dict] = []
        async with aiohttp.ClientSession() as s:
            q = f"?token={token}" if token is not None else ""
            async with s.ws_connect(f"{url}ws{q}") as ws:
                if send is not None:
                    await ws.send_str(json.dumps(send))
                while len(got) < want and not (until and got and until(got[-1])):
                    msg = await asyncio.wait_for(ws.receive(), 10)
                    got.append(json.loads(msg.data))
        return got
    return asyncio.run(go())


@pytest.fixture
def live_server():
    pub = Publisher(hz=0)
    stops: list[tuple[str | None, str]] = []
    srv = ViewServer(SCENE, publisher=pub, token="sesame", on_stop=lambda car, why: stops.append((car, why)),
                     port=0).start()
    try:
        yield srv, pub, stops
    finally:
        srv.close()


def test_stop_needs_the_token(live_server):
    srv, pub, stops = live_server
    got = _ws_client(srv.url, None, {"type": "stop", "car": None}, 2)
    assert got[0] == {"type": "hello", "control": False, "mode": "live"}
    assert got[1]["type"] == "refused" and "token" in got[1]["reason"]
    got = _ws_client(srv.url, "wrong", {"type": "stop", "car": "r1"}, 2)
    assert got[1]["type"] == "refused"
    assert stops == []
    got = _ws_client(srv.url, "sesame", {"type": "stop", "car": "r1"}, 2)
    assert got[0]["control"] is True and got[1] == {"type": "stop_requested", "car": "r1"}
    got = _ws_client(srv.url, "sesame", {"type": "stop", "car": None}, 2)
    assert [c for c, _ in stops] == ["r1", None]


def _stalled_client(port: int) -> socket.socket:
    """A WebSocket client that completes the handshake and then never reads a byte."""
    s = socket.create_connection(("127.0.0.1", port))
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET /ws HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    return s


def test_a_stalled_page_never_holds_up_the_loop_or_the_other_pages(live_server):
    srv, pub, _ = live_server
    stalled = _stalled_client(srv.port)
    time.sleep(0.3)
    big = {"poses": {f"e{i}": [i * 0.001, 1.0, 2.0] for i in range(3000)}}    # ~100 kB a snapshot
    worst = 0.0
    t_end = time.monotonic() + 2.0
    n = 0
    while time.monotonic() < t_end:
        t0 = time.perf_counter()
        pub.offer(lambda: dict(big))
        worst = max(worst, time.perf_counter() - t0)
        n += 1
        time.sleep(0.01)
    assert worst < 0.05, f"offer() took {worst * 1000:.1f} ms with a stalled page"
    # a healthy page opened now still gets the newest snapshot at once
    pub.offer(lambda: {"final": True})
    t0 = time.monotonic()
    got = _ws_client(srv.url, None, None, 1000, until=lambda m: m.get("state", {}).get("final"))
    assert got[-1]["type"] == "state" and got[-1]["state"].get("final") is True
    assert time.monotonic() - t0 < 2.0
    stalled.close()


def test_replay_document_of_a_torn_folder(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    lines = [{"t": 0.0, "kind": "scene", **SCENE},
             {"t": 0.0, "kind": "plan", "scenario": "t", "plan": {"primitives": []}},
             {"t": 0.1, "kind": "poses", "entities": {"r1": [0.1, 0.2, 0.3]}, "captured": {"r1": 0.1}},
             {"t": 0.2, "kind": "poses", "entities": {"r1": [0.2, 0.2, 0.3]}, "captured": {"r1": 0.2}}]
    (run / "events.jsonl").write_text("\n".join(json.dumps(x) for x in lines) + '\n{"t": 0.3, "kind": "po')
    scene, doc = load_run(run)
    assert scene["arena"]["size"] == [4.0, 3.0]
    assert [f["poses"]["r1"][0] for f in doc["frames"]] == [0.1, 0.2]
    assert doc["ended"]["kind"] == "killed" and [e["kind"] for e in doc["events"]] == ["plan"]


def test_video_export_has_a_frame_per_tenth_of_a_second(tmp_path):
    import cv2

    run = tmp_path / "run"
    run.mkdir()
    recs = [{"t": 0.0, "kind": "scene", **SCENE}] + [
        {"t": k * 0.1, "kind": "poses", "entities": {"r1": [k * 0.01, 0.0, 0.0]}, "captured": {"r1": k * 0.1}}
        for k in range(31)]
    (run / "events.jsonl").write_text("".join(json.dumps(x) + "\n" for x in recs))
    out = tmp_path / "run.mp4"
    r = _cli(["view", str(run), "--export", str(out)])
    assert r.returncode == 0, r.stderr
    cap = cv2.VideoCapture(str(out))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 31
    ok, img = cap.read()
    assert ok and img.shape[1] == int((4.0 + 0.3) * 150) // 2 * 2


def _cli(args: list[str]) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "groundstation.cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("args, needle", [
    (["view", "/nonexistent/run"], "no such run folder"),
    (["view", "."], "not a run folder"),
    (["sim", "--view-host", "0.0.0.0"], "--view-host needs --view"),
])
def test_bad_input_is_one_line(args, needle):
    r = _cli(args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr


def test_bad_view_port_and_export_format(tmp_path):
    r = _cli(["sim", "--view", "http"])
    assert r.returncode == 2 and "--view takes a TCP port number" in r.stderr
    run = tmp_path / "run"
    run.mkdir()
    (run / "events.jsonl").write_text(json.dumps({"t": 0.0, "kind": "scene", **SCENE}) + "\n")
    r = _cli(["view", str(run), "--export", str(tmp_path / "x.avi")])
    assert r.returncode == 2 and "unknown format" in r.stderr


def test_view_port_in_use_is_a_clear_error():
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    try:
        with pytest.raises(Exception) as ei:
            ViewServer(SCENE, port=busy.getsockname()[1]).start()
        assert "choose another --view port" in str(ei.value)
    finally:
        busy.close()


def test_threads_end_with_close():
    before = {t.name for t in threading.enumerate()}
    srv = ViewServer(SCENE, replay={"frames": [], "events": []}, port=0).start()
    srv.close()
    assert "tailbot-view" not in {t.name for t in threading.enumerate()} - before

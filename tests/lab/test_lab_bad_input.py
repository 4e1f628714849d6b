"""The lab path's failures, each named with its fix: signing mismatches, a silent link, tagless scenarios."""

from __future__ import annotations

import json
import secrets
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.lab.lab_helpers import ROOT, Server, run_lab

TAGLESS = """schema = 1
name = "tagless"
[arena]
size = [4.0, 4.0]
[[robots]]
id = "r1"
pose = [-1.2, 0.5, 0.0]
[[objects]]
id = "o1"
pose = [-0.6, 0.5, 0.0]
[[goals]]
id = "g1"
position = [0.3, 0.0]
radius = 0.3
[task]
kind = "single"
object = "o1"
goal = "g1"
"""


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "groundstation.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_run_refuses_a_tagless_scenario(tmp_path: Path) -> None:
    f = tmp_path / "tagless.toml"
    f.write_text(TAGLESS)
    res = _cli("run", str(f), "--link", "r1=tcp:127.0.0.1:9", "--source", "0")
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "r1, o1 have no tag" in lines[0] and "tag = { id" in lines[0]


def test_run_with_a_silent_link_keeps_its_records(tmp_path: Path) -> None:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    held: list[socket.socket] = []
    threading.Thread(target=lambda: held.append(srv.accept()[0]), daemon=True).start()
    frames = tmp_path / "frames"
    frames.mkdir()
    try:
        res = _cli("run", "paper_fig3_9", "--link", f"r1=tcp:127.0.0.1:{port}", "--source", str(frames),
                   "--no-sign", "--connect-timeout", "2", "--out", str(tmp_path / "run"), "--json")
    finally:
        srv.close()
    assert res.returncode == 1, res.stderr
    assert "no heartbeat within 2 s from r1" in res.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["started"] is False and "no heartbeat" in summary["reason"]
    assert (tmp_path / "run" / "run.tlog").exists() and (tmp_path / "run" / "events.jsonl").exists()


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_signing_mismatch_is_named_both_ways(tmp_path: Path, micropython: str) -> None:
    key = tmp_path / "lab.key"
    key.write_bytes(secrets.token_bytes(32))
    key.chmod(0o600)
    unkeyed = Server("paper_fig3_9")
    try:            # the run signs, the car has no key: its unsigned heartbeats are dropped, and counted
        cmd = [sys.executable, "-m", "groundstation.cli", "run", "paper_fig3_9", *unkeyed.link_args(),
               "--source", unkeyed.ready["source"], "--key-file", str(key), "--connect-timeout", "3",
               "--out", str(tmp_path / "a")]
        a = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    finally:
        unkeyed.stop()
    assert a.returncode == 1 and "signing mismatch" in a.stderr and "has no signing key" in a.stderr, a.stderr
    keyed = Server("paper_fig3_9", "--key-file", str(key))
    try:            # the car holds a key, the run is unsigned: the car drops every command
        rc, doc, err = run_lab(keyed, "paper_fig3_9", tmp_path / "b")
    finally:
        keyed.stop()
    assert rc == 1 and "signing mismatch" in doc["reason"] and "car signs its frames" in doc["reason"], doc


def _signed_share(srv: Server, seconds: float = 4.0) -> tuple[int, int]:
    """(frames, signed frames) r1 sends in `seconds` (MAVLink 2: incompat flag 1 = signed)."""
    buf = b""
    with socket.create_connection(("127.0.0.1", srv.ready["ports"]["cars"]["r1"]), timeout=1) as c:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                buf += c.recv(65536)
            except TimeoutError:
                pass
    frames = signed = i = 0
    while i + 10 <= len(buf):
        if buf[i] != 0xFD:
            i += 1
            continue
        frames, signed = frames + 1, signed + (buf[i + 2] & 1)
        i += 12 + buf[i + 1] + (13 if buf[i + 2] & 1 else 0)
    return frames, signed


@pytest.mark.timeout(120)
def test_a_raw_key_with_a_whitespace_edge_still_signs(tmp_path: Path) -> None:
    """The cause of a rare test_signing_mismatch_is_named_both_ways failure (its key is random): the
    firmware's load_key stripped a raw key before checking its length."""
    key = tmp_path / "edge.key"
    key.write_bytes(secrets.token_bytes(31) + b"\n")
    key.chmod(0o600)
    srv = Server("paper_fig3_9", "--key-file", str(key), python="cpython")
    try:
        frames, signed = _signed_share(srv)
    finally:
        srv.stop()
    assert frames > 0 and signed == frames, (frames, signed)

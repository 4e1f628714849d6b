"""hil.vehicle: link kinds, pacing and bad input."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent.parent


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.micropython
def test_udpout_reaches_a_udpin_gcs(micropython: str) -> None:
    from pymavlink import mavutil

    from protocol.dialect import ensure_dialect

    ensure_dialect()
    port = _free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="tailbot", source_system=255)
    proc = subprocess.Popen([sys.executable, "-m", "hil.vehicle", "--link", f"udpout:127.0.0.1:{port}", "--id", "9",
                             "--duration", "30"], cwd=str(ROOT), stderr=subprocess.DEVNULL)
    try:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        assert hb is not None and hb.get_srcSystem() == 9 and hb.type == 10
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        gcs.close()


@pytest.mark.micropython
def test_realtime_pacing_and_fast_mode(micropython: str, tmp_path: Path) -> None:
    def run(flag: str) -> float:
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "hil.vehicle", "--link", "udpout:127.0.0.1:9", flag, "--duration",
                            "1.5", "--trace", str(tmp_path / f"t{flag}.jsonl")], cwd=str(ROOT), capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        lines = (tmp_path / f"t{flag}.jsonl").read_text().splitlines()
        assert len(lines) == 150
        return time.monotonic() - t0

    fast = run("--fast")
    real = run("--realtime")
    assert real >= 1.45, f"--realtime ran 1.5 s of simulated time in {real:.2f} s"
    assert fast < real


@pytest.mark.parametrize("url,msg", [
    ("tcpin:127.0.0.1:notaport", "bad link URL"),
    ("bogus", "bad link URL"),
    ("tcp:127.0.0.1:5760", "for GCSes"),
])
def test_bad_link_url_exit_2(url: str, msg: str) -> None:
    r = subprocess.run([sys.executable, "-m", "hil.vehicle", "--link", url], cwd=str(ROOT), capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 2 and msg in r.stderr, r.stderr

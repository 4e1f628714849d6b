"""The version handshake the MAVLink way: a stock pymavlink GCS asks a simulated car (firmware under
MicroPython) for AUTOPILOT_VERSION and gets this tree's build (protocol/build.py)."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from protocol.build import build_identity

ROOT = Path(__file__).resolve().parents[2]


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.micropython
@pytest.mark.timeout(120)
def test_autopilot_version_on_request(micropython: str) -> None:
    from pymavlink import mavutil

    from protocol.dialect import ensure_dialect

    mod = ensure_dialect()
    port = _free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="tailbot", source_system=255)
    car = subprocess.Popen([sys.executable, "-m", "hil.vehicle", "--link", f"udpout:127.0.0.1:{port}", "--id", "4",
                            "--duration", "60"], cwd=str(ROOT), stderr=subprocess.DEVNULL)
    own = build_identity()
    try:
        assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=20) is not None
        for cmd, p1 in ((mod.MAV_CMD_REQUEST_MESSAGE, 148), (mod.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)):
            gcs.mav.command_long_send(4, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0)
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
            assert ack is not None and ack.command == cmd and ack.result == mod.MAV_RESULT_ACCEPTED
            v = gcs.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=5)
            assert v is not None and v.get_srcSystem() == 4
            assert v.flight_sw_version == own.sw_version and v.uid == 4
            assert bytes(v.flight_custom_version).decode() == own.firmware
            assert bytes(v.middleware_custom_version).decode() == own.dialect
            assert v.capabilities & mod.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        gcs.mav.command_long_send(4, 1, mod.MAV_CMD_REQUEST_MESSAGE, 0, 33, 0, 0, 0, 0, 0, 0)   # not served
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.result == mod.MAV_RESULT_UNSUPPORTED
    finally:
        car.terminate()
        car.wait(timeout=10)
        gcs.close()

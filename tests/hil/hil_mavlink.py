"""Decoding a car's transmitted bytes for comparisons between runs (shared by the HIL tests)."""

from __future__ import annotations

from pymavlink import mavutil


def decoded_messages(buf: bytes) -> list:
    """Decoded MAVLink messages; SYS_STATUS.load is the firmware's real CPU load, so it is left out."""
    parser = mavutil.mavlink.MAVLink(None)
    parser.robust_parsing = True
    out = []
    for ch in buf:
        m = parser.parse_char(bytes([ch]))
        if m is not None:
            d = m.to_dict()
            d.pop("load", None)
            out.append((m.get_type(), m.get_srcSystem(), d))
    return out

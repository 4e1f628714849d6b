"""A TCP peer that accepts and closes: one line per link with a count, not ~1000 "EOF on TCP socket"."""

from __future__ import annotations

import socket
import threading

from groundstation.fleet.link import CarLink


def _accept_and_close() -> tuple[int, threading.Thread]:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]

    def serve() -> None:
        conn, _ = srv.accept()
        conn.close()
        srv.close()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    return port, t


def test_eof_is_reported_once_per_link_with_a_count(capfd):
    port, t = _accept_and_close()
    link = CarLink.open("r1", f"tcp:127.0.0.1:{port}")
    t.join(5)
    for k in range(300):
        link.poll(k * 0.01)
    counts = dict(link.link_errors)
    link.close()
    out, err = capfd.readouterr()
    assert "EOF on TCP socket" not in out and out == ""          # nothing on stdout (it carries --json)
    lines = err.strip().splitlines()
    assert len(lines) == 2, lines                                # the first occurrence, then the total on close
    assert "link r1" in lines[0] and "closed the TCP connection" in lines[0]
    (what, n), = counts.items()
    assert n >= 300 and f"x{n} in all" in lines[1]

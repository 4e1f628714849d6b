"""`tailbot sim serve --base-port 0`: every port the OS's choice, bound before the ready line names it.

Why: the lab tests run on two xdist workers at once; a port chosen by probing and handed to a
server is free only until someone else binds it. With port 0 a port in the ready line is the
server's own, so a `tailbot run` can only reach the server it read the line from.
"""

from __future__ import annotations

import socket
from concurrent.futures import ThreadPoolExecutor

import pytest

from groundstation.errors import BadInput
from hil.serve import listen_ports
from hil.vehicle import LinkURLError, TcpIn
from tests.lab.lab_helpers import Server


def _accepts(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=5):
            return True
    except OSError:
        return False


@pytest.mark.timeout(120)
def test_two_servers_at_once_report_distinct_real_ports() -> None:
    with ThreadPoolExecutor(2) as pool:     # both start together, as two xdist workers' servers do
        futures = [pool.submit(Server, "paper_f2", python="cpython") for _ in range(2)]
        servers = []
        for f in futures:
            try:
                servers.append(f.result())
            except Exception:
                for s in servers:
                    s.stop()
                raise
    try:
        ports = [s.ports() for s in servers]
        for s, own in zip(servers, ports, strict=True):
            assert set(s.ready["links"]) == {"r1", "r2"} and len(own) == 3, s.ready
            assert s.ready["links"]["r1"] == f"tcp:127.0.0.1:{s.ready['ports']['cars']['r1']}"
            assert s.ready["source"] == f"http://127.0.0.1:{s.ready['ports']['camera']}/camera.mjpg"
            assert all(_accepts(p) for p in own), s.ready
        every = ports[0] + ports[1]
        assert len(set(every)) == len(every), ports          # distinct within a server and across servers
        with socket.create_connection(("127.0.0.1", servers[0].ready["ports"]["camera"]), timeout=5) as c:
            c.sendall(b"GET /nowhere HTTP/1.0\r\n\r\n")       # the camera port is an HTTP server
            assert c.recv(16).startswith(b"HTTP/")
    finally:
        results = [s.stop() for s in servers]
    assert [rc for rc, _ in results] == [0, 0], [err[-600:] for _, err in results]


def test_listen_ports() -> None:
    assert listen_ports(0, None, ["r1", "r2"]) == ({"r1": 0, "r2": 0}, 0)       # no per-car offsets
    assert listen_ports(0, 7000, ["r1"]) == ({"r1": 0}, 7000)
    assert listen_ports(5760, None, ["r1", "r2"]) == ({"r1": 5760, "r2": 5770}, 6760)   # the SITL-style default
    assert listen_ports(5760, 0, ["r1"]) == ({"r1": 5760}, 0)
    for base, cam, words in ((-1, None, "--base-port -1"), (65536, None, "--base-port 65536"),
                             (5760, -5, "--camera-port -5"), (5760, 70000, "--camera-port 70000"),
                             (65530, 80, "port of r2")):
        with pytest.raises(BadInput, match=words):
            listen_ports(base, cam, ["r1", "r2"])


def test_tcpin_owns_its_port() -> None:
    a = TcpIn("127.0.0.1", 0)
    try:
        assert a.port == a.srv.getsockname()[1] > 0
        assert a.srv.getsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR) == 0     # not needed for port 0
        with pytest.raises(LinkURLError, match=f"cannot listen on 127.0.0.1:{a.port}"):
            TcpIn("127.0.0.1", a.port)
        with pytest.raises(LinkURLError, match=f"cannot listen on 0.0.0.0:{a.port}"):
            TcpIn("0.0.0.0", a.port)                                          # nor beside it on the wildcard
        b = TcpIn("127.0.0.1", 0)
        assert b.port != a.port
        b.close()
    finally:
        a.close()

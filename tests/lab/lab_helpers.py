"""`tailbot sim serve` as a fixture, and `tailbot run` against it: the lab path end to end."""

from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]


class Server:
    """`tailbot sim serve ARGS --base-port 0`: every listener on a port the OS chose for this server,
    bound before the ready line; `ready` is that line (links, source, ports), the only source of URLs.

    (Probing for free ports and handing them to the server was a race: between the probe and the
    server's bind, seconds later, another xdist worker's server or any client's ephemeral port could
    take them.)"""

    def __init__(self, *args: str, python: str = "micropython", fault_stdin: bool = False) -> None:
        cmd = [sys.executable, "-m", "groundstation.cli", "sim", "serve", *args, "--base-port", "0",
               "--python", python, *(["--fault-stdin"] if fault_stdin else [])]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     start_new_session=True, stdin=subprocess.PIPE if fault_stdin else None)
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + 60
        line = ""
        while time.monotonic() < deadline and not line:
            if self.proc.poll() is not None:
                raise AssertionError("sim serve exited: " + self.proc.stderr.read()[-800:])
            if sel.select(timeout=0.5):
                line = self.proc.stdout.readline()
        assert line, "sim serve printed no ready line within 60 s"
        self.ready: dict[str, Any] = json.loads(line)
        ports = self.ready["ports"]
        assert set(ports["cars"]) == set(self.ready["links"]), self.ready
        for car, url in self.ready["links"].items():
            assert url.endswith(f":{ports['cars'][car]}") and ports["cars"][car] > 0, self.ready
        assert f":{ports['camera']}/" in self.ready["source"], self.ready

    def ports(self) -> list[int]:
        """Every port this server listens on (cars', then the camera's)."""
        return [*self.ready["ports"]["cars"].values(), self.ready["ports"]["camera"]]

    def inject(self, command: str) -> None:
        """A fault command on the server's stdin (`--fault-stdin`), applied at its current simulated time."""
        assert self.proc.stdin is not None, "start the Server with fault_stdin=True"
        self.proc.stdin.write(command.rstrip() + "\n")
        self.proc.stdin.flush()

    def link_args(self) -> list[str]:
        return [a for car, url in self.ready["links"].items() for a in ("--link", f"{car}={url}")]

    def stop(self) -> tuple[int, str]:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            rc = self.proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            rc = self.proc.wait(5)
        return rc, self.proc.stderr.read()


def run_lab(server: Server, scenario: str, out: Path, *extra: str, timeout: float = 400) -> tuple[int, dict, str]:
    """`tailbot run` against the server's links and camera; (exit code, JSON document, stderr)."""
    cmd = [sys.executable, "-m", "groundstation.cli", "run", scenario, *server.link_args(),
           "--source", server.ready["source"], "--no-sign", "--out", str(out), "--json", *extra]
    t0 = time.monotonic()
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    doc = json.loads(res.stdout) if res.stdout.strip() else {}
    doc["_wall_s"] = round(time.monotonic() - t0, 1)
    print(f"tailbot run {scenario} {' '.join(extra)}: rc {res.returncode}, {doc['_wall_s']} s wall")
    return res.returncode, doc, res.stderr


def run_lab_injecting(server: Server, scenario: str, out: Path, when: Callable[[list[dict]], bool], command: str,
                      *extra: str, timeout: float = 400) -> tuple[int, dict, str, float | None]:
    """`run_lab`, and `command` injected into the server once `when(events so far)` holds (events.jsonl is
    flushed per record; polled every 0.1 s): a fault lands in a phase of the mission however late that phase
    comes on a loaded machine. Returns run_lab's triple and the run time (s) of the newest event at the
    injection (None: the phase never came)."""
    cmd = [sys.executable, "-m", "groundstation.cli", "run", scenario, *server.link_args(),
           "--source", server.ready["source"], "--no-sign", "--out", str(out), "--json", *extra]
    t0 = time.monotonic()
    with open(out.parent / f"{out.name}.stdout", "w+") as so, open(out.parent / f"{out.name}.stderr", "w+") as se:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=so, stderr=se, text=True)
        injected: float | None = None
        reader = EventTail(out / "events.jsonl")
        try:
            while proc.poll() is None:
                if time.monotonic() - t0 > timeout:
                    proc.kill()
                    raise AssertionError(f"tailbot run did not end within {timeout} s")
                if injected is None:
                    events = reader.read()
                    if events and when(events):
                        server.inject(command)
                        injected = float(events[-1]["t"])
                time.sleep(0.1)
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
        so.seek(0)
        se.seek(0)
        text, err = so.read(), se.read()
    doc = json.loads(text) if text.strip() else {}
    doc["_wall_s"] = round(time.monotonic() - t0, 1)
    print(f"tailbot run {scenario} ({command!r} at {injected}): rc {proc.returncode}, {doc['_wall_s']} s wall")
    return proc.returncode, doc, err, injected


class EventTail:
    """The records of an events.jsonl being written, read on from where the last read ended (a torn last
    line waits for the next read)."""

    def __init__(self, path: Path) -> None:
        self.path, self.offset, self.events = path, 0, []

    def read(self) -> list[dict]:
        try:
            with open(self.path, "rb") as f:
                f.seek(self.offset)
                data = f.read()
        except OSError:
            return self.events
        end = data.rfind(b"\n") + 1
        for line in data[:end].splitlines():
            self.events.append(json.loads(line))
        self.offset += end
        return self.events


def tlog_messages(path: Path) -> list[Any]:
    from pymavlink import mavutil

    from protocol.dialect import ensure_dialect

    ensure_dialect()
    mlog = mavutil.mavlink_connection(str(path), dialect="tailbot")
    out = []
    while (m := mlog.recv_match()) is not None:
        out.append(m)
    return out


def stop_acks(path: Path) -> list[Any]:
    """The cars' COMMAND_ACKs of MAV_CMD_DO_FLIGHTTERMINATION (185), accepted (0)."""
    return [m for m in tlog_messages(path) if m.get_type() == "COMMAND_ACK" and m.command == 185 and m.result == 0]


def arm_commands(path: Path) -> list[Any]:
    return [m for m in tlog_messages(path) if m.get_type() == "COMMAND_LONG" and m.command == 400
            and m.param1 == 1.0]

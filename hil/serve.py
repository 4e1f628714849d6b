"""`tailbot sim serve [SCENARIO]`: the HIL as a lab stand-in, like ArduPilot's SITL for a whole arena.

One physics world with all of the scenario's cars and objects, each car's firmware under
MicroPython on its own MAVLink link (TCP, SITL-style ports: car i on BASE_PORT + 10*i), and the
virtual camera served as an MJPEG stream over HTTP, everything paced to the wall clock. With
`--base-port 0` every listener takes a free port the OS chooses (no per-car offsets), which is what
scripts and tests should use. Every port is bound before the ready line: when ready it prints one
JSON line on stdout,

    {"links": {"r1": "tcp:127.0.0.1:5760", ...}, "source": URL,
     "ports": {"cars": {"r1": 5760, ...}, "camera": 6760}, "scenario": NAME, "seed": N}

`links` and `source` being the arguments `tailbot run` takes, every port in it already bound and
listened on by this server (the OS's choice for port 0, read off the sockets); it serves until
SIGTERM or Ctrl-C, then exits 0. Every `--status-every` s (wall clock) it prints a status line on
stderr with its achieved real-time factor (simulated s per wall s over that window, as Gazebo
shows it), with a WARNING below 0.9x: a paced simulation that falls behind the wall clock moves
the cars late against the ground station's time. With `--fault-stdin` it takes fault commands on
stdin while it serves (`reboot r1`, `link-outage r2 3`, `gcs-heartbeat-drop 2`, ...), each starting
when read, so a fault lands in a phase of the mission (mid-dock, mid-tow) whenever that phase comes.
No ground station runs here: poses reach the cars only from
whoever connects (`tailbot run` tracks the stream and sends them), exactly as in a lab. The fault
flags of `tailbot sim` work here too.

    tailbot sim serve paper_fig3_9 --base-port 5760
    tailbot run paper_fig3_9 --link r1=tcp:127.0.0.1:5760 --source http://127.0.0.1:6760/camera.mjpg --no-sign
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from groundstation.errors import BadInput
from groundstation.scenario import load_scenario

CAMERA_PORT_OFFSET = 1000          # default camera port: BASE_PORT + 1000 (6760 for 5760)
RTF_WARN = 0.9                     # real-time factor below which the status line warns


@dataclass
class RealTimeMeter:
    """Achieved real-time factor over windows of `every` wall seconds: `sample(sim_s)` returns a status
    record when a window closed (else None); `total(sim_s)` the factor over the whole serve."""

    every: float = 10.0
    wall: Any = time.monotonic
    _w0: float = field(default=-1.0, init=False)
    _s0: float = 0.0
    _wl: float = 0.0
    _sl: float = 0.0

    def sample(self, sim_s: float) -> dict[str, Any] | None:
        w = self.wall()
        if self._w0 < 0:
            self._w0, self._s0, self._wl, self._sl = w, sim_s, w, sim_s
            return None
        if w - self._wl < self.every:
            return None
        rtf = (sim_s - self._sl) / (w - self._wl)
        self._wl, self._sl = w, sim_s
        return {"sim_s": round(sim_s, 1), "rtf": round(rtf, 3), "window_s": self.every, "slow": rtf < RTF_WARN}

    def total(self, sim_s: float) -> float | None:
        w = self.wall()
        return round((sim_s - self._s0) / (w - self._w0), 3) if self._w0 >= 0 and w > self._w0 else None


def status_line(st: dict[str, Any]) -> str:
    line = f"tailbot sim serve: status: sim {st['sim_s']:.1f} s, real-time factor {st['rtf']:.2f}x " \
           f"(last {st['window_s']:g} s) " + json.dumps({"event": "rtf", **st})
    if st["slow"]:
        line = ("tailbot sim serve: WARNING: real-time factor " + f"{st['rtf']:.2f}x < {RTF_WARN}x: the "
                "simulation falls behind the wall clock (an overloaded machine); cars move late\n" + line)
    return line


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=None, help="scenario file or shipped name (default paper_fig3_9)")
    p.add_argument("--seed", type=int, default=None, help="random seed of the world and faults (default: the scenario's)")
    p.add_argument("--base-port", type=int, default=5760,
                   help="TCP port of the first car's MAVLink link; car i listens on BASE_PORT + 10*i (default 5760); "
                        "0: every car (and, without --camera-port, the camera) on a free port the OS chooses, "
                        "read them from the ready line")
    p.add_argument("--camera-port", type=int, default=None,
                   help=f"HTTP port of the camera stream (default BASE_PORT + {CAMERA_PORT_OFFSET}, or 0 with "
                        "--base-port 0); 0: a free port the OS chooses")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--camera-hz", type=float, default=10.0, help="camera frame rate (default 10)")
    p.add_argument("--status-every", type=float, default=10.0,
                   help="seconds between status lines with the achieved real-time factor (default 10; 0: none)")
    p.add_argument("--python", default="micropython", choices=("micropython", "cpython"),
                   help="interpreter for the firmware (default micropython)")
    p.add_argument("--heap", default=None, metavar="SIZE",
                   help="firmware MicroPython heap, e.g. 128k (default: the board file's declared heap)")
    p.add_argument("--key-file", default=None,
                   help="provision this signing key into every car before boot (as `tailbot flash` does)")
    p.add_argument("--fault-stdin", action="store_true",
                   help="read fault commands on stdin while serving, one a line, each from the simulated time it "
                        "is read: reboot CAR | stall CAR S | link-outage [CAR] S | camera-dropout S | "
                        "gcs-heartbeat-drop S (hil/faults.py); a bad line is reported on stderr and skipped")
    # test-only (hil/README.md): provision this build.json instead of this tree's identity, i.e. serve
    # cars "flashed from another tree", so `tailbot preflight`'s build check can be proved to fail
    p.add_argument("--firmware-build", default=None, help=argparse.SUPPRESS)
    from groundstation.view.options import add_view_arguments

    add_view_arguments(p)


def _check_port(name: str, port: int, *, any_ok: bool = False) -> None:
    """A TCP port 1-65535 (or, with `any_ok`, 0: the OS chooses) or BadInput."""
    if any_ok and port == 0:
        return
    if not 1 <= port <= 65535:
        raise BadInput(f"{name} {port} is not a TCP port (1-65535{', or 0 for one the OS chooses' if any_ok else ''})")


def listen_ports(base_port: int, camera_port: int | None, cars: list[str]) -> tuple[dict[str, int], int]:
    """Each car's port and the camera's to bind; 0 is "the OS chooses" (then no per-car offsets)."""
    _check_port("--base-port", base_port, any_ok=True)
    if camera_port is None:
        camera_port = 0 if base_port == 0 else base_port + CAMERA_PORT_OFFSET
    _check_port("--camera-port", camera_port, any_ok=True)
    if base_port == 0:
        return {car: 0 for car in cars}, camera_port
    ports = {car: base_port + 10 * i for i, car in enumerate(cars)}
    for car, port in ports.items():
        _check_port(f"--base-port (port of {car})", port)
    return ports, camera_port


def main(args: argparse.Namespace) -> int:
    from groundstation.view.options import view_options
    from hil.faults import plan_from_namespace
    from hil.simrun import fault_plan
    from hil.tags import with_default_tags
    from hil.vehicle import LinkURLError, TcpIn

    view_options(args)                      # --view-host without --view: refused before any port is bound
    sc = load_scenario(args.scenario)
    sc, assigned = with_default_tags(sc)
    seed = sc.seed if args.seed is None else args.seed
    if not (args.camera_hz > 0):
        raise BadInput(f"--camera-hz must be > 0, got {args.camera_hz}")
    if not (getattr(args, "status_every", 10.0) >= 0):
        raise BadInput(f"--status-every must be >= 0 s, got {args.status_every}")
    ports, cam_port = listen_ports(args.base_port, args.camera_port, [r.id for r in sc.robots])
    extra = plan_from_namespace(args, seed)
    from hil.simrun import SimOptions

    faults = fault_plan(sc, seed, SimOptions(faults=extra))
    key = None
    if args.key_file:
        from groundstation.fleet.link import read_key_file

        key = read_key_file(args.key_file)
    build = _read_build(args.firmware_build) if getattr(args, "firmware_build", None) else None
    endpoints: dict[str, Any] = {}
    try:            # bound and listening here, before the ready line names them (port 0: the OS's choice)
        for car, port in ports.items():
            endpoints[car] = TcpIn(args.host, port)
    except LinkURLError as exc:
        for e in endpoints.values():
            e.close()
        raise BadInput(f"{exc}: is another `tailbot sim serve` or SITL running? choose --base-port "
                       "(0: free ports the OS chooses)") from None
    try:
        from hil.mjpeg import FrameHub, MjpegServer

        hub = FrameHub()
        camera = MjpegServer(hub, args.host, cam_port)
    except OSError as exc:
        for e in endpoints.values():
            e.close()
        raise BadInput(f"cannot serve the camera on {args.host}:{cam_port}: {exc.strerror}; choose --camera-port "
                       "(0: a free port the OS chooses)") from None
    return _serve(sc, seed, args, faults, endpoints, hub, camera, key, assigned, build)


def ready_line(host: str, endpoints: dict[str, Any], camera: Any, scenario: str, seed: int) -> dict[str, Any]:
    """The ready line's document: the ports actually bound (the OS's choice for port 0), read off the
    listening sockets themselves, never recomputed from the arguments."""
    cars = {car: e.port for car, e in endpoints.items()}
    return {"links": {car: f"tcp:{host}:{port}" for car, port in cars.items()}, "source": camera.url,
            "ports": {"cars": cars, "camera": camera.port}, "scenario": scenario, "seed": seed}


def _read_build(path: str) -> dict[str, Any]:
    """A build.json document (protocol/build.py's `BuildId.to_json()`) for the hidden --firmware-build."""
    try:
        doc = json.loads(open(path).read())
    except (OSError, ValueError) as exc:
        raise BadInput(f"--firmware-build {path}: {exc}; give a build.json as protocol/build.py writes it") from None
    if not isinstance(doc, dict) or not {"sw", "dialect", "firmware"} <= set(doc):
        raise BadInput(f"--firmware-build {path}: expected keys sw, dialect, firmware (protocol/build.py)")
    return doc


def provision_tails(orch: Any, sc: Any) -> None:
    """Each car's TAIL_LEN is its scenario tail's length, as a lab sets it on the car it fits the tail to.

    Why: the firmware ships TAIL_LEN 0.7 m, so `tailbot run`'s preflight refused every scenario with other
    tails (paper_fig4_6's 1 m: the soak of issue 30 never armed)."""
    import json
    from pathlib import Path

    for r in sc.robots:
        fw = orch.firmware.get(r.id)
        if fw is None:
            continue
        f = Path(getattr(fw, "data_dir", orch.data_dir / r.id)) / "params.json"
        f.parent.mkdir(parents=True, exist_ok=True)
        try:
            cur = json.loads(f.read_text()) if f.exists() else {}
        except ValueError:
            cur = {}
        f.write_text(json.dumps({**(cur if isinstance(cur, dict) else {}), "TAIL_LEN": float(r.tail.length)}))


def _stdin_commands() -> list[str]:
    """Lines read from stdin by a daemon thread, appended to the returned list as they arrive."""
    lines: list[str] = []

    def read() -> None:
        for line in sys.stdin:
            if line.strip():
                lines.append(line)

    threading.Thread(target=read, name="fault-stdin", daemon=True).start()
    return lines


def _apply_command(injector: Any, line: str, now: float) -> None:
    try:
        injector.command(line, now)
    except BadInput as exc:
        print(f"tailbot sim serve: {exc}", file=sys.stderr, flush=True)


def _serve(sc: Any, seed: int, args: argparse.Namespace, faults: Any, endpoints: dict[str, Any], hub: Any,
           camera: Any, key: bytes | None, assigned: dict[str, Any], build: dict[str, Any] | None = None) -> int:
    from hil.faults import FaultInjector
    from hil.inproc import loop_pose_lag, provision_firmware_params
    from hil.orchestrator import Orchestrator
    from hil.radio import RadioParams
    from hil.simrun import provision_keys

    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    from groundstation.view.options import view_options

    live = None
    opts = view_options(args)
    if opts is not None:
        from groundstation.view.live import LiveView
        from groundstation.view.scene import scene_json

        live = LiveView(scene_json(sc), opts, "tailbot sim serve")
        # no ground station here: STOP ALL ends the serve as SIGTERM does (every simulated motor stops)
        live.server.on_stop = lambda car, why: stop.set() if car is None else None

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    radio = faults.radio(RadioParams.from_table((sc.hil or {}).get("radio")))
    orch = Orchestrator(sc, seed, python=args.python, camera=True, realtime=True, radio_params=radio,
                        camera_hz=args.camera_hz, endpoints=endpoints, heap=args.heap)
    meter: RealTimeMeter | None = None
    try:
        provision_firmware_params(orch, loop_pose_lag(orch, 0.05))
        provision_tails(orch, sc)
        if build is not None:
            for fw in orch.firmware.values():
                fw.build = build
        if key is not None:
            provision_keys(orch, key)
        notes: list[str] = []
        injector = FaultInjector(faults, orch, notify=lambda m: print(f"tailbot sim serve: {m}", file=sys.stderr,
                                                                      flush=True))
        orch.on_frame(lambda image, t: hub.publish(image) if injector.frame_ok(t) else None)
        orch.start()
        if live is not None:
            live.start()
        if assigned:
            notes.append("tags assigned from the HIL's free ranges: " + json.dumps(assigned))
        if not faults.empty:
            notes.append("injected faults: " + "; ".join(faults.describe()))
        for n in notes:
            print(f"tailbot sim serve: {n}", file=sys.stderr, flush=True)
        print(json.dumps(ready_line(args.host, endpoints, camera, sc.name, seed)), flush=True)
        every = float(getattr(args, "status_every", 10.0))
        if every > 0:
            meter = RealTimeMeter(every)
        commands = _stdin_commands() if getattr(args, "fault_stdin", False) else None
        while not stop.is_set():
            while commands:
                _apply_command(injector, commands.pop(0), orch.clock.now())
            injector.before_step(orch.clock.now())
            orch.step_until(orch.clock.now() + 0.02)
            if live is not None:
                live.observe_world(orch)
            st = meter.sample(orch.clock.now()) if meter is not None else None
            if st is not None:
                print(status_line(st), file=sys.stderr, flush=True)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if live is not None:
            live.close()
        camera.close()
        orch.close()
    rtf = meter.total(orch.clock.now()) if meter is not None else None
    tail = f", real-time factor {rtf:.2f}x overall" if rtf is not None else ""
    print(f"tailbot sim serve: stopped after {orch.clock.now():.1f} s{tail}", file=sys.stderr, flush=True)
    return 0



"""One simulated Tailbot car serving MAVLink on a link URL, like ArduPilot's SITL.

Why: lets any MAVLink GCS (pymavlink, MAVProxy, QGroundControl) or our own ground station talk
to the real firmware (under MicroPython) driving a simulated car, with no hardware. The car is
a FirmwareProcess on the sim HAL plus the pymunk physics world (car, chain tail, the scenario's
objects; `--world kinematic` for a bare bicycle model); the vehicle also plays the tracker and
feeds the firmware its own pose (TAILBOT_POSE, entity 0) at --pose-hz, since no camera runs here.

    python -m hil.vehicle --link tcpin:127.0.0.1:5760 [--id 1] [--python cpython] [--realtime|--fast]
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import socket
import sys
import tempfile
import time
from pathlib import Path

from hil.firmware_runner import FirmwareError, FirmwareProcess
from hil.kinematic import KinematicWorld


class LinkURLError(ValueError):
    """A link URL that cannot be parsed or opened."""


def exclusive_listen(sock: socket.socket, port: int) -> None:
    """Socket options so a listener on `port` is this process's alone, yet a restart may reuse the port.

    SO_REUSEADDR means different things per OS. On Linux it only lets a listener bind over the old
    connections (TIME_WAIT, ESTABLISHED) of a server that has stopped listening there; no second
    socket may listen on a port that has a listener, wildcard address or not. On Windows it lets a
    second process bind the very port another listens on (it then gets some of the connections);
    SO_EXCLUSIVEADDRUSE is the safe option there. On macOS/BSD it lets 127.0.0.1:P bind beside a
    listener on 0.0.0.0:P (connections to 127.0.0.1 then go to the newcomer), so it is not set: a
    fixed port may be refused for a TIME_WAIT period after a restart. Port 0 (the OS chooses a free
    port) needs neither.
    """
    if port == 0:
        return
    if sys.platform.startswith("linux"):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    elif hasattr(socket, "SO_EXCLUSIVEADDRUSE"):            # Windows
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_EXCLUSIVEADDRUSE, 1)


class TcpIn:
    """Listen on HOST:PORT; one client at a time (a new client replaces the old one)."""

    def __init__(self, host: str, port: int) -> None:
        """Bind and listen now (port 0: one the OS chooses, see `port`), so the port is ours once this returns."""
        self.srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        exclusive_listen(self.srv, port)
        try:
            self.srv.bind((host, port))
            self.srv.listen(1)       # in the try: two sockets may both bind a port, only one listens on it
        except OSError as exc:
            self.srv.close()
            raise LinkURLError("cannot listen on %s:%d: %s" % (host, port, exc.strerror)) from None
        self.srv.setblocking(False)
        self.port: int = self.srv.getsockname()[1]
        self.conn: socket.socket | None = None

    def _accept(self) -> None:
        try:
            conn, _ = self.srv.accept()
        except BlockingIOError:
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if self.conn is not None:
            self.conn.close()
        self.conn = conn

    def read(self) -> bytes:
        self._accept()
        if self.conn is None:
            return b""
        chunks = []
        while True:
            try:
                data = self.conn.recv(65536)
            except BlockingIOError:
                break
            except OSError:
                data = b""
            if not data:
                self.conn.close()
                self.conn = None
                break
            chunks.append(data)
        return b"".join(chunks)

    def write(self, data: bytes) -> None:
        if self.conn is None:
            return
        try:
            self.conn.sendall(data)
        except OSError:
            self.conn.close()
            self.conn = None

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.srv.close()


class Udp:
    """udpout: send to HOST:PORT (and to whoever answers); udpin: bind HOST:PORT, answer the last sender."""

    def __init__(self, host: str, port: int, bind: bool) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if bind:
            try:
                self.sock.bind((host, port))
            except OSError as exc:
                raise LinkURLError("cannot bind %s:%d: %s" % (host, port, exc.strerror)) from None
            self.peer: tuple[str, int] | None = None
        else:
            self.peer = (host, port)
        self.sock.setblocking(False)

    def read(self) -> bytes:
        chunks = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, ConnectionRefusedError):
                break
            self.peer = addr
            chunks.append(data)
        return b"".join(chunks)

    def write(self, data: bytes) -> None:
        if self.peer is None:
            return
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            pass

    def close(self) -> None:
        self.sock.close()


class Serial:
    """A serial device or pty through pyserial (non-blocking)."""

    def __init__(self, path: str, baud: int) -> None:
        import serial

        try:
            self.port = serial.Serial(path, baudrate=baud, timeout=0, write_timeout=0)
        except (serial.SerialException, OSError) as exc:
            raise LinkURLError("cannot open serial device %s: %s" % (path, exc)) from None

    def read(self) -> bytes:
        n = self.port.in_waiting
        return self.port.read(n) if n else b""

    def write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except Exception:  # a full pty buffer with nobody reading: drop, like a radio would
            pass

    def close(self) -> None:
        self.port.close()


def _host_port(rest: str, url: str) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit():
        raise LinkURLError("bad link URL %r: expected KIND:HOST:PORT, e.g. tcpin:127.0.0.1:5760" % url)
    return host or "127.0.0.1", int(port)


def open_link(url: str, baud: int = 57600) -> TcpIn | Udp | Serial:
    """tcpin:HOST:PORT | udpout:HOST:PORT | udpin:HOST:PORT | /dev/ttyX (or a pty path)."""
    kind, sep, rest = url.partition(":")
    if sep and kind == "tcpin":
        return TcpIn(*_host_port(rest, url))
    if sep and kind == "udpout":
        return Udp(*_host_port(rest, url), bind=False)
    if sep and kind == "udpin":
        return Udp(*_host_port(rest, url), bind=True)
    if sep and kind in ("tcp", "udp"):
        raise LinkURLError("link kind %r is for GCSes; a vehicle serves tcpin:, udpout: or udpin:" % kind)
    if url.startswith("/") or url.startswith("COM"):
        return Serial(url, baud)
    raise LinkURLError("bad link URL %r: use tcpin:HOST:PORT, udpout:HOST:PORT, udpin:HOST:PORT or a device path" % url)


class MavFrameSplitter:
    """Holds back an incomplete trailing MAVLink frame so complete frames can be forwarded alone."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def feed(self, data: bytes) -> bytes:
        self.buf.extend(data)
        buf = self.buf
        i = 0
        n = len(buf)
        while i < n:
            stx = buf[i]
            if stx == 0xFD:
                if i + 3 > n:
                    break
                flen = 12 + buf[i + 1] + (13 if buf[i + 2] & 1 else 0)
            elif stx == 0xFE:
                if i + 2 > n:
                    break
                flen = 8 + buf[i + 1]
            else:
                i += 1
                continue
            if i + flen > n:
                break
            i += flen
        out = bytes(buf[:i])
        del buf[:i]
        return out


TRACKER_SYSID = 254
TRACKER_COMPID = 197   # MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY-ish: "the pose source"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--link", required=True, help="tcpin:HOST:PORT, udpout:HOST:PORT, udpin:HOST:PORT or a serial device")
    p.add_argument("--id", type=int, default=1, help="MAVLink system id of the car (1..250, default 1)")
    p.add_argument("--python", default="micropython", help="firmware interpreter: micropython (default) or cpython")
    p.add_argument("--heap", default=None, metavar="SIZE",
                   help="firmware MicroPython heap, e.g. 128k (default: the board file's declared heap)")
    p.add_argument("--data", default=None, help="firmware data dir (params, journal); default: a fresh temp dir")
    p.add_argument("--pose", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "THETA"),
                   help="start pose in the arena frame (m, m, rad)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--realtime", dest="speedup", action="store_const", const=1.0,
                      help="pace simulated time at wall-clock speed (default)")
    pace.add_argument("--fast", dest="speedup", action="store_const", const=0.0,
                      help="run as fast as possible (tests)")
    pace.add_argument("--speedup", dest="speedup", type=float, help="pace at K x real time")
    p.set_defaults(speedup=1.0)
    p.add_argument("--pose-hz", type=float, default=20.0, help="tracker pose feed rate (0 = off; GCS sends poses)")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this much simulated time (s, 0 = run)")
    p.add_argument("--trace", default=None, help="write one JSON line per tick (t, speed, steer, gcs_rx bytes)")
    p.add_argument("--baud", type=int, default=57600, help="serial baud rate (serial links only)")
    p.add_argument("--world", default="physics", choices=("physics", "kinematic"),
                   help="physics: pymunk car with its chain tail and the scenario's objects (default); "
                        "kinematic: a bicycle model without tail or objects")
    p.add_argument("--scenario", default=None,
                   help="scenario whose arena and objects surround the car (physics world; default: an empty "
                        "5 m x 5 m arena); the car takes --pose")
    p.add_argument("--seed", type=int, default=1, help="physics seed")
    p.add_argument("--publish-poses", default=None, metavar="FILE",
                   help="append the world's truth poses as JSON lines {t, poses: {id: [x, y, theta]}} at "
                        "--publish-hz (a stand-in for an overhead camera: render them with hil.camera)")
    p.add_argument("--publish-hz", type=float, default=30.0, help="rate of --publish-poses (default 30)")


class PhysicsCar:
    """One car of the pymunk world (hil.world.World) behind the KinematicWorld calls this module makes."""

    ROBOT = "car"

    def __init__(self, car_id: int, pose: tuple[float, float, float], scenario_ref: str | None, seed: int) -> None:
        from dataclasses import replace

        from groundstation.scenario import Arena, Robot, Scenario, Task, load_scenario
        from hil.world import World

        self.name = self.ROBOT                # the car's id in published poses
        if scenario_ref is not None:
            sc = load_scenario(scenario_ref)
            base = sc.robots[0] if sc.robots else Robot(self.ROBOT, pose)
            self.name = base.id
            sc = replace(sc, robots=(replace(base, id=self.ROBOT, pose=tuple(pose)),))
        else:
            sc = Scenario(name="vehicle", arena=Arena(size=(5.0, 5.0)), robots=(Robot(self.ROBOT, tuple(pose)),),
                          objects=(), goals=(), task=Task(kind="multi", formula="true"))
        self.world = World.from_scenario(sc, seed)
        self.car_id = car_id
        self.cars = {car_id: self}

    # KinematicWorld-compatible surface used by run()
    @property
    def x(self) -> float:
        return self.world.poses()[self.ROBOT][0]

    @property
    def y(self) -> float:
        return self.world.poses()[self.ROBOT][1]

    @property
    def theta(self) -> float:
        return self.world.poses()[self.ROBOT][2]

    def velocity(self, car_id: int) -> tuple[float, float, float]:
        return self.world.velocities()[self.ROBOT]

    def sensors(self, car_id: int) -> dict:
        return self.world.sensors(self.ROBOT)

    def set_command(self, car_id: int, speed: float, steer: float, hook: int = 0) -> None:
        self.world.set_command(self.ROBOT, speed, steer, hook)

    def truth(self) -> dict[str, list[float]]:
        """Every body's pose, the car under its scenario id (what --publish-poses writes)."""
        return {(self.name if k == self.ROBOT else k): [round(v, 5) for v in p] for k, p in self.world.poses().items()}

    def step(self, dt: float) -> None:
        sub = max(1, int(round(dt / self.world.params.dt)))
        for _ in range(sub):
            self.world.step(dt / sub)


class _Stop:
    flag = False


def _pose_frame(packer: object, t_us: int, x: float, y: float, th: float, vx: float, vy: float, om: float) -> bytes:
    return packer.pack("TAILBOT_POSE", time_usec=t_us, x=x, y=y, theta=th, vx=vx, vy=vy, omega=om,
                       entity=0, flags=1)


def _check_pose(args: argparse.Namespace) -> None:
    """--pose must put the whole car inside the arena (the scenario's, or the default 5 m x 5 m one)."""
    from groundstation.errors import BadInput
    from groundstation.scenario import Arena, load_scenario
    from hil.params import PhysicsParams

    if args.world != "physics" and args.scenario is None:
        return                                 # a bare kinematic car has no walls
    arena = load_scenario(args.scenario).arena if args.scenario else Arena(size=(5.0, 5.0))
    pp = PhysicsParams()
    margin = math.hypot(pp.car_length, pp.car_width) / 2
    x, y, _ = args.pose
    if not arena.contains(x, y, margin=margin):
        raise BadInput(f"--pose {x:g} {y:g}: the car would not fit inside the {arena.size[0]:g} m x "
                       f"{arena.size[1]:g} m arena (centred on 0, 0); give X within +-{arena.size[0] / 2 - margin:.2f} "
                       f"and Y within +-{arena.size[1] / 2 - margin:.2f}")


def _check_args(args: argparse.Namespace) -> None:
    """--id, --speedup, --pose and --heap, before anything is opened."""
    from groundstation.errors import BadInput

    if not 1 <= args.id <= 250:
        raise BadInput("--id must be 1..250, got %d" % args.id)
    if args.speedup is not None and args.speedup < 0:
        raise BadInput("--speedup must be >= 0")
    _check_pose(args)
    if args.heap is not None:
        from hil.firmware_runner import parse_heap

        try:
            parse_heap(args.heap)
        except ValueError as exc:
            raise BadInput(f"--heap: {exc}") from None


def _make_world(args: argparse.Namespace) -> PhysicsCar | KinematicWorld:
    x, y, th = args.pose
    if args.world == "physics":
        return PhysicsCar(args.id, (x, y, th), args.scenario, args.seed)
    world = KinematicWorld()
    world.add_car(args.id, x, y, th)
    return world


def _pose_packer(data_dir: Path) -> object:
    """The tracker's MAVLink packer; a provisioned car (signing.key in its data dir) only obeys signed poses."""
    from protocol import codec

    key_file = data_dir / "signing.key"
    signing = None
    if key_file.exists():
        from groundstation.fleet.link import read_key_file

        signing = codec.Signing(read_key_file(key_file), link_id=1)
    return codec.Packer(TRACKER_SYSID, TRACKER_COMPID, signing=signing)


class _Outputs:
    """--trace and --publish-poses files of a run (either may be absent)."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.trace = open(args.trace, "w", buffering=1) if args.trace else None   # noqa: SIM115
        self.publish = open(args.publish_poses, "a", buffering=1) if args.publish_poses else None   # noqa: SIM115
        self.publish_us = int(1e6 / args.publish_hz) if args.publish_hz > 0 else 0
        self.next_publish = 0

    def write(self, world: PhysicsCar | KinematicWorld, car_id: int, t_us: int, act: dict, gcs_rx: int) -> None:
        if self.publish and self.publish_us and t_us >= self.next_publish:
            self.next_publish = t_us + self.publish_us
            c = world.cars[car_id]
            truth = world.truth() if hasattr(world, "truth") else {"car": [c.x, c.y, c.theta]}
            self.publish.write(json.dumps({"t": round(t_us * 1e-6, 4), "poses": truth}) + "\n")
        if self.trace:
            c = world.cars[car_id]
            self.trace.write(json.dumps({"t": t_us, "speed": act["speed"], "steer": act["steer"],
                                         "gcs_rx": gcs_rx, "x": round(c.x, 4), "y": round(c.y, 4)}) + "\n")

    def close(self) -> None:
        for f in (self.trace, self.publish):
            if f:
                f.close()


def _serve(args: argparse.Namespace, fw: FirmwareProcess, link: TcpIn | Udp | Serial,
           world: PhysicsCar | KinematicWorld, packer: object, out: _Outputs, stop: _Stop) -> int:
    """The lockstep loop: link bytes (and the tracker's pose) in, one firmware tick, physics, tx out."""
    splitter = MavFrameSplitter()
    tick_us = fw.tick_us
    dt = tick_us * 1e-6
    t_us = 0
    next_pose = 0
    pose_us = int(1e6 / args.pose_hz) if args.pose_hz > 0 else 0
    wall0 = time.monotonic()
    while not stop.flag:
        if args.duration and t_us * 1e-6 >= args.duration:
            break
        gcs = link.read()
        frames = splitter.feed(gcs) if gcs else b""
        rx = frames
        if pose_us and t_us >= next_pose:
            next_pose = t_us + pose_us
            c = world.cars[args.id]
            vx, vy, om = world.velocity(args.id)
            rx = _pose_frame(packer, t_us, c.x, c.y, c.theta, vx, vy, om) + rx
        try:
            act, tx = fw.tick(t_us, world.sensors(args.id), rx)
        except FirmwareError as exc:
            print("tailbot sim vehicle: %s" % exc, file=sys.stderr)
            return 1
        world.set_command(args.id, act["speed"], act["steer"], act["hook"])
        world.step(dt)
        if tx:
            link.write(tx)
        out.write(world, args.id, t_us, act, len(frames))
        t_us += tick_us
        if args.speedup and args.speedup > 0:
            ahead = (t_us * 1e-6) / args.speedup - (time.monotonic() - wall0)
            if ahead > 0:
                time.sleep(ahead)
            elif ahead < -1.0:
                wall0 -= ahead + 1.0    # fell behind by > 1 s: do not try to catch up in a burst
    return 0


def run(args: argparse.Namespace) -> int:
    """Serve one car until interrupted (or --duration of simulated time); returns an exit code."""
    from groundstation.errors import BadInput

    _check_args(args)
    try:
        link = open_link(args.link, baud=args.baud)
    except LinkURLError as exc:
        raise BadInput(str(exc)) from None
    tmp = None if args.data else tempfile.TemporaryDirectory(prefix="tailbot-vehicle-")
    data_dir = Path(args.data) if args.data else Path(tmp.name)
    world = _make_world(args)
    fw = FirmwareProcess(args.id, data_dir, python=args.python, heap=args.heap)
    stop = _Stop()

    def _on_signal(signum: int, frame: object) -> None:
        stop.flag = True

    old = signal.signal(signal.SIGTERM, _on_signal)
    out = _Outputs(args)
    packer = _pose_packer(data_dir)
    try:
        try:
            fw.start()
        except FirmwareError as exc:
            print("tailbot sim vehicle: %s" % exc, file=sys.stderr)
            return 1
        print("tailbot sim vehicle: car %d (%s firmware, data %s) on %s" % (args.id, args.python, data_dir, args.link),
              file=sys.stderr, flush=True)
        return _serve(args, fw, link, world, packer, out, stop)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
        fw.close()
        link.close()
        out.close()
        if tmp is not None:
            tmp.cleanup()
    return 0


def main(argv: list[str] | None = None) -> int:
    from groundstation.errors import BadInput

    p = argparse.ArgumentParser(prog="python -m hil.vehicle", description=__doc__.split("\n\n")[0])
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return run(args)
    except BadInput as exc:
        print("tailbot: error: %s" % " ".join(str(exc).split()), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

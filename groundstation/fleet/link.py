"""The I/O shell: open a MAVLink URL with pymavlink, pump bytes between it and a CarSession, record.

`CarLink.poll(now)` reads whatever has arrived (never blocks), feeds the session, sends what the
session asks for and writes both directions to the recorder. Call it from a wall-clock loop
(`run_until`) or between the HIL orchestrator's lockstep steps. Every write to the connection and
the recorder goes through `io_lock`, so a second thread (fleet/keeper.py's heartbeat keeper) may
send a heartbeat while the loop is busy.
"""

from __future__ import annotations

import math
import os
import re
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from groundstation.errors import BadInput, LinkError
from groundstation.fleet.session import CarSession, SessionConfig, adopt_target
from groundstation.fleet.wire import ENTITY_OWN, MAV_TYPE_GCS, Outgoing, gcs_heartbeat

NET_SCHEMES = ("tcp", "tcpin", "udpin", "udpout", "udp", "udpbcast")
URL_HELP = ("use tcp:HOST:PORT, tcpin:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT "
            "or a serial device path such as /dev/ttyUSB0 (optionally DEVICE,BAUD)")
MAV_COMP_ID_MISSIONPLANNER = 190


class PacketSink(Protocol):
    def packet(self, t: float, raw: bytes, link: int = 0) -> None: ...


def check_url(url: str) -> tuple[str, str]:
    """Validate a link URL; returns (kind, url) with kind "net" or "serial", or raises BadInput."""
    if not url or url != url.strip():
        raise BadInput(f"empty or padded link URL {url!r}: {URL_HELP}")
    m = re.fullmatch(r"([a-z]+):(.*)", url)
    if m and len(m.group(1)) > 1:           # "C:..." style drive letters are not schemes
        scheme, rest = m.groups()
        if scheme not in NET_SCHEMES:
            raise BadInput(f"unknown link URL scheme {scheme!r} in {url!r}: {URL_HELP}")
        hp = re.fullmatch(r"([^:]*):(\d+)", rest)
        if not hp or not (0 < int(hp.group(2)) < 65536):
            raise BadInput(f"link URL {url!r} needs HOST:PORT with a port in 1..65535: {URL_HELP}")
        return "net", url
    device = url.split(",")[0]
    if "," in url and not url.split(",", 1)[1].isdigit():
        raise BadInput(f"serial link {url!r}: the part after ',' must be a baud rate: {URL_HELP}")
    if re.fullmatch(r"COM\d+", device) or os.path.exists(device):
        return "serial", url
    if device.startswith("/dev/") or os.sep in device:
        raise BadInput(f"serial device {device!r} does not exist: plug the radio/USB cable in or fix the path")
    raise BadInput(f"unknown link URL {url!r}: {URL_HELP}")


def dialect_name() -> str:
    """Make the Tailbot dialect available to mavutil (MAVLink 2); falls back to common without it."""
    os.environ["MAVLINK20"] = "1"
    try:
        from protocol.dialect import ensure_dialect  # type: ignore[import-not-found]
    except ImportError:
        return "common"
    ensure_dialect()
    return "tailbot"


def open_mavlink(url: str, *, source_system: int = 255, source_component: int = MAV_COMP_ID_MISSIONPLANNER,
                 baud: int = 57600, connect_retries: int = 1) -> Any:
    """mavutil connection for `url` after validating it (BadInput) and opening it (LinkError)."""
    kind, url = check_url(url)
    from pymavlink import mavutil

    dialect = dialect_name()
    if kind == "serial" and "," in url:
        url, b = url.split(",", 1)
        baud = int(b)
    try:
        return mavutil.mavlink_connection(url, baud=baud, source_system=source_system,
                                          source_component=source_component, dialect=dialect,
                                          retries=connect_retries, reconnect_delay=0.2, autoreconnect=False)
    except (OSError, ValueError) as exc:
        raise LinkError(f"cannot open link {url!r}: {exc}") from exc
    except Exception as exc:  # pyserial's SerialException is not an OSError
        raise LinkError(f"cannot open link {url!r}: {exc}") from exc


class CarLink:
    """A CarSession bound to one mavutil connection (one car per link)."""

    def __init__(self, session: CarSession, conn: Any, *, recorder: PacketSink | None = None,
                 key: bytes | None = None, discover: bool = False, max_reads: int = 500) -> None:
        self.session = session
        self.conn = conn
        self.recorder = recorder
        self.discover = discover
        self.max_reads = max_reads
        self._now = 0.0
        self._tx_t = 0.0                 # caller time of the frame being sent (the recorder's stamp)
        self.sent = 0
        self.link_id = 0                 # 0-3: this link in the tlog (Fleet numbers its links)
        self.io_lock = threading.Lock()  # connection writes + recorder (Fleet shares one for all links)
        self.last_heartbeat: float | None = None   # caller time of the last GCS heartbeat sent
        self.dropped_unsupported: dict[str, int] = {}
        self.signed = key is not None
        session.link_signed = self.signed
        _check_key(key)
        if key is not None:
            # reject unsigned frames, but through a callback so pymavlink counts them (reject_count):
            # a car without a key is then diagnosed as such, not as a dead radio
            conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=_reject_unsigned)
        conn.mav.set_send_callback(self._sent)
        self.link_errors: dict[str, int] = {}
        for hook in ("handle_eof", "handle_disconnect"):   # EOF on read, reset/EPIPE on write: one report
            if callable(getattr(conn, hook, None)):
                setattr(conn, hook, self._reporter("the peer closed the TCP connection (EOF or reset)"))

    @classmethod
    def open(cls, car: str, url: str, *, sysid: int | None = None, compid: int = 1,
             config: SessionConfig | None = None, recorder: PacketSink | None = None,
             key: bytes | None = None, baud: int = 57600) -> CarLink:
        """Open `url` for car `car`; with `sysid=None` the first car heartbeat on the link is adopted."""
        _check_key(key)
        conn = open_mavlink(url, baud=baud)
        session = CarSession(car, (sysid or 1, compid), config)
        return cls(session, conn, recorder=recorder, key=key, discover=sysid is None)

    # --- pump -----------------------------------------------------------------------------------
    def poll(self, now: float) -> int:
        """Read all pending input, run the session at `now`, send its output; returns messages read."""
        self._now = now
        n = 0
        for _ in range(self.max_reads):
            try:
                msg = self.conn.recv_msg()
            except (OSError, ConnectionError) as exc:
                raise LinkError(f"link {self.session.car} failed: {exc}") from exc
            if msg is None:
                break
            n += 1
            name = msg.get_type()
            if name == "BAD_DATA":
                continue
            if self.recorder is not None:
                with self.io_lock:
                    self.recorder.packet(now, bytes(msg.get_msgbuf()), self.link_id)
            sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
            fields = msg.to_dict()
            if self.discover and name == "HEARTBEAT" and int(fields["type"]) != MAV_TYPE_GCS:
                adopt_target(self.session, sysid, compid)
                self.discover = False
            self.session.receive(now, name, sysid, compid, fields)
        if n and not self.session.peer_signed:     # frames with a signature block (counted with or without a key)
            sig = getattr(getattr(self.conn, "mav", None), "signing", None)
            self.session.peer_signed = bool(getattr(sig, "sig_count", 0))
        for out in self.session.poll(now):
            self.send(out)
        return n

    def send(self, out: Outgoing, now: float | None = None) -> None:
        """Send one message, stamped `now` in the records (default: the time of the current poll)."""
        mav = self.conn.mav
        enc = getattr(mav, out.name.lower() + "_encode", None)
        if enc is None:
            out = self._fallback(out)
            if out is None:
                return
            enc = getattr(mav, out.name.lower() + "_encode")
        try:
            with self.io_lock:
                self._tx_t = self._now if now is None else now
                mav.send(enc(**out.fields))
        except (OSError, ConnectionError) as exc:
            raise LinkError(f"link {self.session.car} failed while sending {out.name}: {exc}") from exc

    def send_heartbeat(self, now: float) -> None:
        """A GCS heartbeat now, outside the session's cadence (the keeper's gap filler)."""
        self.send(gcs_heartbeat(), now)

    def _fallback(self, out: Outgoing) -> Outgoing | None:
        """Without the Tailbot dialect, the own pose goes as ATT_POS_MOCAP; other entities are dropped."""
        self.dropped_unsupported[out.name] = self.dropped_unsupported.get(out.name, 0) + 1
        if out.name == "TAILBOT_POSE" and out.fields["entity"] == ENTITY_OWN:
            f = out.fields
            h = f["theta"] / 2
            return Outgoing("ATT_POS_MOCAP", {"time_usec": f["time_usec"], "q": [math.cos(h), 0.0, 0.0, math.sin(h)],
                                              "x": f["x"], "y": f["y"], "z": 0.0})
        return None

    def _reporter(self, what: str) -> Callable[[], None]:
        """Replaces pymavlink's per-read print (on stdout, ~1000 lines a run): one stderr line per link
        and kind, then a count (`link_errors`, and a total line on close)."""
        def report() -> None:
            n = self.link_errors[what] = self.link_errors.get(what, 0) + 1
            if n == 1:
                print(f"tailbot: link {self.session.car}: {what}; check that the car (or simulator) is running "
                      "(repeats are counted, not printed)", file=sys.stderr, flush=True)
        return report

    def _sent(self, mavmsg: Any) -> None:
        """pymavlink's send callback (inside `send`, under `io_lock`)."""
        self.sent += 1
        if mavmsg.get_type() == "HEARTBEAT":
            self.last_heartbeat = self._tx_t
        if self.recorder is not None:
            self.recorder.packet(self._tx_t, bytes(mavmsg.get_msgbuf()), self.link_id)

    def close(self) -> None:
        for what, n in self.link_errors.items():
            if n > 1:
                print(f"tailbot: link {self.session.car}: {what} x{n} in all", file=sys.stderr, flush=True)
        self.link_errors = {}
        try:
            self.conn.close()
        except OSError:
            pass

    # --- wall-clock helpers (lab use and CLI) ---------------------------------------------------
    def run_until(self, done: Callable[[], bool], timeout: float, clock: Callable[[], float] = time.monotonic,
                  period: float = 0.005) -> bool:
        """Poll on the wall clock until `done()` or `timeout` s; returns done()."""
        end = clock() + timeout
        while True:
            self.poll(clock())
            if done():
                return True
            if clock() >= end:
                return False
            time.sleep(period)


DEFAULT_KEY = Path("~/.config/tailbot/signing.key")   # the lab key (`tailbot keys new`); one definition


def _reject_unsigned(mav: Any, msg_id: int) -> bool:
    return False


def _check_key(key: bytes | None) -> None:
    if key is not None and len(key) != 32:
        raise BadInput(f"signing key must be 32 bytes, got {len(key)}: make one with `tailbot keys new`")


def read_key_file(path: str | Path) -> bytes:
    """A 32-byte signing key from a file written by `tailbot keys new` (raw bytes or hex)."""
    p = Path(path).expanduser()
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise BadInput(f"cannot read signing key {p}: {exc.strerror}; make one with `tailbot keys new`") from exc
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode())
        except ValueError:
            pass
    if len(data) == 32:
        return data
    raise BadInput(f"signing key {p} is not 32 bytes (or 64 hex digits); make one with `tailbot keys new`")

"""A bare firmware rig for the reliability tests: the real firmware (FirmwareProcess) on a kinematic
car, driven tick by tick with frames from our codec playing the ground station and the tracker.

Why not the fleet code: these tests check the firmware's own guarantees (exactly-once, failsafes,
bounded queues) with full control over which frames arrive when, including none at all.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hil.firmware_runner import FirmwareProcess
from hil.kinematic import KinematicWorld
from protocol import codec
from protocol import messages as M
from protocol import script as S

GCS = (255, 190)
TRACKER = (254, 191)         # compid 1 would look like another car's own-pose telemetry


class Rig:
    """One car: `run(seconds)` ticks the firmware with heartbeats / poses as configured."""

    def __init__(self, data_dir: Path, python: str = "micropython", sysid: int = 1,
                 pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.sysid = sysid
        self.fw = FirmwareProcess(sysid, data_dir, python=python)
        self.world = KinematicWorld()
        self.world.add_car(sysid, *pose)
        self.gcs = codec.Packer(*GCS)
        self.tracker = codec.Packer(*TRACKER)
        self.parser = codec.Parser()
        self.t_us = 0
        self.heartbeat = True
        self.poses = True
        self.rx: list[bytes] = []
        self.msgs: list[tuple[float, Any]] = []
        self.speeds: list[tuple[float, float]] = []
        self.tx_per_tick: list[int] = []
        self._next_hb = 0
        self._next_pose = 0
        self.fw.start()

    # --- frames ---------------------------------------------------------------------------------
    def send(self, name: str, **fields: Any) -> bytes:
        frame = self.gcs.pack(name, **fields)
        self.rx.append(frame)
        return frame

    def command(self, command: int, *params: float, confirmation: int = 0) -> bytes:
        p = list(params) + [0.0] * (7 - len(params))
        return self.send("COMMAND_LONG", target_system=self.sysid, target_component=1, command=command,
                         confirmation=confirmation, param1=p[0], param2=p[1], param3=p[2], param4=p[3],
                         param5=p[4], param6=p[5], param7=p[6])

    # --- time -----------------------------------------------------------------------------------
    @property
    def now(self) -> float:
        return self.t_us * 1e-6

    def tick(self) -> None:
        rx = b"".join(self.rx)
        self.rx = []
        if self.heartbeat and self.t_us >= self._next_hb:
            self._next_hb = self.t_us + 200_000
            rx = self.gcs.pack("HEARTBEAT", type=M.MAV_TYPE_GCS, autopilot=8, base_mode=0, custom_mode=0,
                               system_status=4) + rx
        if self.poses and self.t_us >= self._next_pose:
            self._next_pose = self.t_us + 50_000
            c = self.world.cars[self.sysid]
            rx = self.tracker.pack("TAILBOT_POSE", time_usec=self.t_us, x=c.x, y=c.y, theta=c.theta,
                                   entity=0, flags=1) + rx
        act, tx = self.fw.tick(self.t_us, self.world.sensors(self.sysid), rx)
        self.world.set_command(self.sysid, act["speed"], act["steer"], act["hook"])
        self.world.step(self.fw.tick_us * 1e-6)
        self.speeds.append((self.now, act["speed"]))
        self.tx_per_tick.append(len(tx))
        if tx:
            self.parser.feed(tx)
            while (m := self.parser.get()) is not None:
                self.msgs.append((self.now, m))
        self.t_us += self.fw.tick_us

    def run(self, seconds: float) -> None:
        end = self.t_us + int(seconds * 1e6)
        while self.t_us < end:
            self.tick()

    def run_until(self, pred, timeout: float) -> Any:
        """Tick until pred(msg) holds for a new message; returns it (None on timeout)."""
        start = len(self.msgs)
        end = self.t_us + int(timeout * 1e6)
        while self.t_us < end:
            self.tick()
            for _, m in self.msgs[start:]:
                if pred(m):
                    return m
            start = len(self.msgs)
        return None

    def since(self, t: float, name: str) -> list[Any]:
        return [m for tt, m in self.msgs if tt >= t and m.name == name]

    # --- operations -----------------------------------------------------------------------------
    def arm(self) -> bool:
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        ack = self.run_until(lambda m: m.name == "COMMAND_ACK" and m.fields["command"] == 400, 2.0)
        return ack is not None and ack.fields["result"] == M.MAV_RESULT_ACCEPTED

    def upload(self, script: S.Script) -> int:
        """MISSION upload, answering every item request; returns the MISSION_ACK type."""
        items = S.to_mission_items(script, self.sysid, 1)
        self.send("MISSION_COUNT", target_system=self.sysid, target_component=1, count=len(items), mission_type=0)
        end = self.t_us + 5_000_000
        seen = len(self.msgs)
        while self.t_us < end:
            self.tick()
            for _, m in self.msgs[seen:]:
                if m.name == "MISSION_REQUEST_INT":
                    self.send("MISSION_ITEM_INT", **items[m.fields["seq"]])
                elif m.name == "MISSION_ACK":
                    return int(m.fields["type"])
            seen = len(self.msgs)
        raise AssertionError("no MISSION_ACK within 5 s")

    def start(self, script_id: int, confirmation: int = 0) -> bytes:
        return self.command(M.TAILBOT_CMD_SCRIPT_START, float(script_id), confirmation=confirmation)

    def acks(self, command: int, since: float = 0.0) -> list[int]:
        return [m.fields["result"] for m in self.since(since, "COMMAND_ACK") if m.fields["command"] == command]

    def close(self) -> None:
        self.fw.close()


def line_script(sid: int, x: float, y: float = 0.0, speed: float = 0.4, timeout: float = 30.0) -> S.Script:
    return S.Script(sid, [S.Segment("LINE", speed=speed, end=0, timeout=timeout, x=x, y=y)])


def journal(data_dir: Path) -> dict[int, int]:
    import json

    doc = json.loads((data_dir / "exec.json").read_text())
    return {int(a): int(b) for a, b in doc["runs"]}


# --------------------------------------------------------------------------------------------- codec fuzz

_INT = {"B": (0, 255), "b": (-128, 127), "H": (0, 65535), "h": (-32768, 32767), "I": (0, 2**32 - 1),
        "i": (-(2**31), 2**31 - 1), "Q": (0, 2**64 - 1), "q": (-(2**63), 2**63 - 1)}


def _random_fields(rng, msgid: int) -> dict:
    import re
    import struct

    _n, _c, _w, fmt, names, alens = M.MESSAGES[msgid]
    codes = re.findall(r"\d*([A-Za-z])", fmt[1:])
    out = {}
    for name, code, n in zip(names, codes, alens, strict=True):
        def one(code=code):
            if code in "fd":
                return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e6, 1e6)))[0]
            lo, hi = _INT.get(code, (0, 255))
            return rng.randint(lo, hi)
        if code == "s":
            out[name] = bytes(rng.randrange(32, 127) for _ in range(rng.randrange(0, n or 1)))
        elif n:
            out[name] = [one() for _ in range(n)]
        else:
            out[name] = one()
    return out


def _msg_key(m) -> tuple:
    return (m.msgid, m.sysid, m.compid, m.seq, repr(sorted(m.fields.items())))


def fuzz_pools(seed: int, n_valid: int = 400, n_bad: int = 4000, signing=None):
    """Valid frames (and their decoded keys) plus mutated ones: bit flips, cuts, inserted and deleted
    bytes, wrong length bytes, random garbage, frames with a forged signature block."""
    import random

    rng = random.Random(seed)
    ids = sorted(M.MESSAGES)
    valid, keys = [], set()
    for _ in range(n_valid):
        mid = rng.choice(ids)
        pk = codec.Packer(rng.randrange(1, 256), rng.randrange(256), signing=signing)
        pk.seq = rng.randrange(256)
        f = pk.pack(M.MESSAGES[mid][0], **_random_fields(rng, mid))
        p = codec.Parser(signing)
        p.feed(f)
        m = p.get()
        assert m is not None, "a freshly packed frame does not decode"
        valid.append(f)
        keys.add(_msg_key(m))
    bad = []
    for _ in range(n_bad):
        b = bytearray(rng.choice(valid))
        r = rng.random()
        if r < 0.35:
            for _ in range(rng.randint(1, 3)):
                i = rng.randrange(len(b))
                b[i] ^= 1 << rng.randrange(8)
        elif r < 0.5:
            b = b[:rng.randrange(1, len(b))]
        elif r < 0.6:
            b.insert(rng.randrange(len(b)), rng.getrandbits(8))
        elif r < 0.7:
            del b[rng.randrange(len(b))]
        elif r < 0.8:
            b[1] = rng.randrange(256)                         # wrong payload length
        elif r < 0.9:
            b = bytearray(rng.getrandbits(8) for _ in range(rng.randrange(1, 300)))
            if b and rng.random() < 0.5:
                b[0] = 0xFD
        else:
            b[2] |= 1                                         # claims a signature that is not there
            b += bytes(rng.getrandbits(8) for _ in range(13))
        bad.append(bytes(b))
    return valid, keys, bad


def fuzz_codec(n_frames: int, seed: int = 1, signing_key: bytes | None = None) -> dict:
    """Feed n_frames (half valid, half mutated, in random-sized chunks) through the firmware's parser.

    Returns counts; `phantoms` are decoded messages that were never sent (possible on an unsigned
    link when a mutation happens to pass the CRC-16; must be 0 on a signed one)."""
    import random

    rng = random.Random(seed)
    sign_tx = codec.Signing(signing_key, link_id=1, clock_us=lambda: 10**15) if signing_key else None
    valid, keys, bad = fuzz_pools(seed, signing=sign_tx)
    rx_sign = codec.Signing(signing_key, accept_unsigned=False, clock_us=lambda: 10**15) if signing_key else None
    parser = codec.Parser(rx_sign)
    got = phantoms = sent_valid = 0
    chunk: list[bytes] = []
    size = 0
    for i in range(n_frames):
        if rng.random() < 0.5:
            f = valid[rng.randrange(len(valid))]
            sent_valid += 1
        else:
            f = bad[rng.randrange(len(bad))]
        chunk.append(f)
        size += len(f)
        if size > 60_000 or i == n_frames - 1:
            data = b"".join(chunk)
            chunk, size = [], 0
            k = 0
            while k < len(data):
                step = rng.randrange(1, 4096)
                parser.feed(data[k:k + step])
                k += step
                while (m := parser.get()) is not None:
                    got += 1
                    if _msg_key(m) not in keys:
                        phantoms += 1
    return {"frames": n_frames, "valid_sent": sent_valid, "decoded": got, "phantoms": phantoms,
            "stats": parser.stats}

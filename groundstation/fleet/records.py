"""Run records: a .tlog of all MAVLink traffic, a JSON-lines event log and a summary JSON per run.

Every record is flushed as it is written, so a run killed with SIGKILL leaves files that read up to
the last record. Output folders are never overwritten: a new timestamped folder under `runs/`, or
`--out DIR` when DIR is new or empty.
"""

from __future__ import annotations

import json
import math
import os
import struct
import time
from dataclasses import asdict, is_dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from groundstation.errors import BadInput

TLOG_NAME = "run.tlog"
EVENTS_NAME = "events.jsonl"
SUMMARY_NAME = "summary.json"


def new_run_dir(out: str | Path | None = None, base: str | Path = "runs", label: str = "") -> Path:
    """Create the output folder: `out` if it is new or empty, else a fresh `base/<UTC time>[-label]`."""
    if out is not None:
        p = Path(out)
        if p.exists():
            if not p.is_dir():
                raise BadInput(f"--out {p} is a file; name a new or empty folder")
            if any(p.iterdir()):
                raise BadInput(f"--out {p} is not empty and runs are never overwritten; name a new folder")
        else:
            try:
                p.mkdir(parents=True)
            except OSError as exc:
                raise BadInput(f"cannot create --out {p}: {exc.strerror}") from exc
        return p
    root = Path(base)
    root.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    suffix = f"-{label}" if label else ""
    for n in range(1000):
        p = root / (f"{stamp}{suffix}" if n == 0 else f"{stamp}{suffix}-{n}")
        try:
            p.mkdir()          # atomic: two runs started in the same second get different folders
            return p
        except FileExistsError:
            continue
    raise BadInput(f"too many runs named {stamp}{suffix} in {root}; clean up old runs")


class TlogWriter:
    """`.tlog`: for each packet an 8-byte big-endian µs UNIX timestamp, then the raw MAVLink frame."""

    def __init__(self, path: str | Path, epoch: float | None = None) -> None:
        self.path = Path(path)
        self._f = open(self.path, "xb", buffering=0)
        self.epoch = time.time() if epoch is None else epoch   # UNIX time of t = 0 of the caller's clock
        self._t0: float | None = None
        self.packets = 0

    def packet(self, t: float, raw: bytes, link: int = 0) -> None:
        """Write one frame seen at caller time `t` (seconds; the first `t` maps to `epoch`) on `link`.

        The link id (0-3) goes in the timestamp's low 2 bits, as mavutil reads it back (`msg._link`):
        with two cars the GCS's own frames (system 255 on every link) stay apart per link."""
        if self._t0 is None:
            self._t0 = t
        usec = (int((self.epoch + (t - self._t0)) * 1e6) & ~3) | (link & 3)
        self._f.write(struct.pack(">Q", usec) + raw)       # unbuffered: one write per record
        self.packets += 1

    def close(self) -> None:
        self._f.close()


def _jsonable(x: Any) -> Any:
    if is_dataclass(x) and not isinstance(x, type):
        return _jsonable(asdict(x))
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, (str, int, bool)) or x is None:
        return x
    if isinstance(x, bytes):
        return x.hex()
    if hasattr(x, "tolist"):
        return _jsonable(x.tolist())
    if isinstance(x, Path):
        return str(x)
    return repr(x)


class EventLog:
    """JSON lines `{"t": ..., "kind": ..., ...}`; each line written and flushed in one call."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._f = open(self.path, "x", encoding="utf-8", buffering=1)
        self.count = 0

    def write(self, t: float, kind: str, **data: Any) -> None:
        rec = {"t": round(t, 6), "kind": kind}
        rec.update(_jsonable(data))
        self._f.write(json.dumps(rec, separators=(",", ":")) + "\n")
        self._f.flush()
        self.count += 1

    def close(self) -> None:
        self._f.close()


def read_events(path: str | Path) -> list[dict[str, Any]]:
    """Event records up to the last complete line (a torn last line from a kill is skipped)."""
    out = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return out


def write_json_atomic(path: str | Path, doc: Any) -> None:
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(_jsonable(doc), indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, p)


class RunRecorder:
    """The three records of one run in `folder`; pass it as the `recorder` of every CarLink."""

    def __init__(self, folder: str | Path, epoch: float | None = None) -> None:
        self.folder = Path(folder)
        self.tlog = TlogWriter(self.folder / TLOG_NAME, epoch)
        self.events = EventLog(self.folder / EVENTS_NAME)
        self.summary_path = self.folder / SUMMARY_NAME

    def packet(self, t: float, raw: bytes, link: int = 0) -> None:
        self.tlog.packet(t, raw, link)

    def event(self, t: float, kind: str, **data: Any) -> None:
        self.events.write(t, kind, **data)

    def summary(self, doc: dict[str, Any]) -> None:
        """Write (or rewrite) summary.json atomically; call at the end and at checkpoints."""
        self._summary, self._summary_packets = doc, self.tlog.packets
        write_json_atomic(self.summary_path, {"tlog": TLOG_NAME, "events": EVENTS_NAME,
                                              "packets": self.tlog.packets, **doc})

    def close(self) -> None:
        """Close the records; a summary written before the last frames (a refused run's: the heartbeat
        keeper still ran until the links closed) is rewritten with the final frame count."""
        doc = getattr(self, "_summary", None)
        if doc is not None and getattr(self, "_summary_packets", None) != self.tlog.packets:
            self.summary(doc)
        self.tlog.close()
        self.events.close()

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

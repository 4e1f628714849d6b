"""The firmware's build identity: version, a hash of the dialect and a hash of the firmware's sources.

Why: a car flashed from an older tree (another dialect, other firmware sources) fails only mid-run,
as odd protocol errors. The identity is computed on the ground side only (CPython; never copied to
the board): `tailbot flash` and the HIL write it as `build.json` into the car's data dir, the
firmware reports it in AUTOPILOT_VERSION (firmware/version.py), and `tailbot preflight` compares the
car's answer with the identity of its own tree (`build_identity()`), naming the part that differs.
The hashes are 8 hex characters, as ArduPilot reports its git hash in `flight_custom_version`.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BUILD_FILE = "build.json"
# protocol/ modules the firmware imports at run time (generate.py, dialect.py, build.py stay on the ground)
PROTOCOL_RUNTIME = ("__init__.py", "codec.py", "wire.py", "wire_request.py", "script.py")
FIRMWARE_VERSION_TYPE_OFFICIAL = 255         # MAVLink FIRMWARE_VERSION_TYPE, the low byte of flight_sw_version
HASH_CHARS = 8                               # flight_custom_version / middleware_custom_version: 8 bytes


@dataclass(frozen=True)
class BuildId:
    version: str        # "0.1.0": the tailbot distribution the firmware was built from
    dialect: str        # sha256 of protocol/tailbot.xml, first 8 hex characters ("" when unknown)
    firmware: str       # sha256 of the firmware's runtime sources, first 8 hex characters ("" when unknown)

    @property
    def sw_version(self) -> int:
        """AUTOPILOT_VERSION.flight_sw_version: major<<24 | minor<<16 | patch<<8 | type."""
        return encode_version(self.version)

    def to_json(self) -> dict[str, object]:
        return {"version": self.version, "sw": self.sw_version, "dialect": self.dialect, "firmware": self.firmware}


def encode_version(version: str) -> int:
    parts = [int(p) if p.isdigit() else 0 for p in version.split(".")[:3]]
    parts += [0] * (3 - len(parts))
    major, minor, patch = (min(max(p, 0), 255) for p in parts)
    return (major << 24) | (minor << 16) | (patch << 8) | FIRMWARE_VERSION_TYPE_OFFICIAL


def decode_version(sw: int) -> str:
    """"0.1.0" from flight_sw_version; "none" for 0 (a car without build.json)."""
    if not sw:
        return "none"
    return f"{(sw >> 24) & 0xFF}.{(sw >> 16) & 0xFF}.{(sw >> 8) & 0xFF}"


def runtime_files(root: Path = ROOT) -> list[tuple[Path, str]]:
    """(file, path on the board) of every source the car runs: firmware/**/*.py and protocol's runtime part."""
    fw = root / "firmware"
    out = [(p, p.relative_to(fw).as_posix()) for p in sorted(fw.rglob("*.py")) if "__pycache__" not in p.parts]
    out += [(root / "protocol" / n, "protocol/" + n) for n in PROTOCOL_RUNTIME if (root / "protocol" / n).exists()]
    return out


def _digest(chunks: list[tuple[str, bytes]]) -> str:
    h = hashlib.sha256()
    for name, data in chunks:
        h.update(name.encode() + b"\0" + data + b"\0")
    return h.hexdigest()[:HASH_CHARS]


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("tailbot")
    except Exception:  # noqa: BLE001 - not installed (a source checkout): the pyproject's version
        import tomllib

        try:
            return str(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"])
        except (OSError, KeyError, ValueError):
            return "0.0.0"


def build_identity(root: Path = ROOT) -> BuildId:
    """The identity of the tree at `root` (its firmware/ and protocol/ directories)."""
    xml = root / "protocol" / "tailbot.xml"
    dialect = hashlib.sha256(xml.read_bytes()).hexdigest()[:HASH_CHARS] if xml.exists() else ""
    files = runtime_files(root)
    firmware = _digest([(rel, p.read_bytes()) for p, rel in files]) if files else ""
    return BuildId(_version(), dialect, firmware)


def write_build(data_dir: Path, build: BuildId | dict[str, object] | None = None) -> Path:
    """Write `build.json` (this tree's identity, or the given one) into a car's data dir."""
    doc = (build or build_identity()).to_json() if not isinstance(build, dict) else build
    data_dir.mkdir(parents=True, exist_ok=True)
    path = data_dir / BUILD_FILE
    path.write_text(json.dumps(doc))
    return path

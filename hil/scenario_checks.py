"""The scenario checks of the `[hil]` tables, run by groundstation.scenario_check for every command.

Why here: the readers of `[hil.physics]`, `[hil.radio]`, `[hil.faults]` and `[hil.camera]` are the
HIL's, and the ground-station core must not import the HIL (import-linter layers), so the HIL
registers these checks (and the car footprint from `[hil.physics]`) when it is imported; the
`tailbot` CLI imports it, so `tailbot scenarios FILE` reports a typo in `[hil.physics]` with its line
exactly as `tailbot sim` would.
"""

from __future__ import annotations

import re
from typing import Any

from groundstation.errors import BadInput
from groundstation.scenario import Scenario, did_you_mean
from groundstation.scenario_check import Locator, register

HIL_TABLES = ("physics", "radio", "faults", "camera")


def car_size(sc: Scenario) -> tuple[float, float]:
    """The car body (length, width) in m: `[hil.physics]` car_length/car_width over the defaults."""
    from hil.params import PhysicsParams

    phys = sc.hil.get("physics") if isinstance(sc.hil, dict) else None
    try:
        pp = PhysicsParams.from_table(phys if isinstance(phys, dict) else None)
    except BadInput:
        pp = PhysicsParams()                     # check_hil reports the table's own problem with its line
    return pp.car_length, pp.car_width


def check_hil(sc: Scenario, loc: Locator) -> None:
    hil = sc.hil or {}
    for k, v in hil.items():
        if k not in HIL_TABLES:
            raise loc.fail(f"hil.{k}", f"unknown [hil] table{did_you_mean(k, HIL_TABLES)}; allowed: "
                                       f"{', '.join(HIL_TABLES)}")
        if not isinstance(v, dict):
            raise loc.fail(f"hil.{k}", f"must be a table ([hil.{k}])")
    if "physics" in hil:
        from hil.params import PhysicsParams

        _per_key(loc, "physics", hil["physics"], lambda t: PhysicsParams.from_table(t))
    if "radio" in hil:
        from hil.radio import RadioParams

        _per_key(loc, "radio", hil["radio"], lambda t: RadioParams.from_table(t))
    if "faults" in hil:
        from hil.faults import plan_from_table

        _per_key(loc, "faults", hil["faults"],
                 lambda t: plan_from_table(t, None, sc.seed).check_cars(r.id for r in sc.robots))
    if "camera" in hil:
        _camera(loc, hil["camera"])


def _known(table: str) -> list[str]:
    from dataclasses import fields

    if table == "physics":
        from hil.params import PhysicsParams

        return [f.name for f in fields(PhysicsParams)]
    if table == "radio":
        from hil.radio import RadioParams

        return [f.name for f in fields(RadioParams)]
    from hil.faults import KNOWN_KEYS

    return list(KNOWN_KEYS)


def _per_key(loc: Locator, table: str, values: dict[str, Any], check: Any) -> None:
    """Run the HIL's own reader one key at a time (so the error has that key's line), then on the table."""
    for k, v in values.items():
        try:
            check({k: v})
        except BadInput as exc:
            msg = _strip(str(exc), table, k)
            hint = did_you_mean(k, _known(table)) if k not in _known(table) else ""
            msg = msg.replace(";", hint + ";", 1) if ";" in msg else msg + hint
            raise loc.fail(f"hil.{table}.{k}", msg) from None
    try:
        check(values)
    except BadInput as exc:
        raise loc.fail(f"hil.{table}", _strip(str(exc), table, None)) from None


def _strip(msg: str, table: str, key: str | None) -> str:
    """Drop the reader's own `[hil.x]` / `<scenario>: hil.x.k:` prefix (the locator adds file, line and key)."""
    msg = " ".join(msg.split())
    msg = re.sub(rf"^(<scenario>(:\d+)?: )?hil\.{table}(\.{re.escape(key)})?: ", "", msg) if key else msg
    return re.sub(rf"^\[hil\.{table}\] ", "", msg)


def _camera(loc: Locator, opts: dict[str, Any]) -> None:
    from hil.camera import VirtualCamera

    for k, v in opts.items():
        want = VirtualCamera.HIL_KEYS.get(k)
        key = f"hil.camera.{k}"
        if want is None:
            raise loc.fail(key, f"unknown key{did_you_mean(k, VirtualCamera.HIL_KEYS)}; allowed: "
                                f"{', '.join(sorted(VirtualCamera.HIL_KEYS))}")
        if want is float and (isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0):
            raise loc.fail(key, f"must be a number >= 0, got {v!r}")
        if want is bool and not isinstance(v, bool):
            raise loc.fail(key, f"must be true or false, got {v!r}")
        if want is list and (not isinstance(v, list)
                             or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
            raise loc.fail(key, f"must be a list of numbers, got {v!r}")
        if k == "tilt" and len(v) != 2:
            raise loc.fail(key, f"must be [roll, pitch] in radians, got {v!r}")


register(check_hil, car_size)

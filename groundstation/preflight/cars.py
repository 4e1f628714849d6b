"""Car checks: pure functions over what each car answered (heartbeat, AUTOPILOT_VERSION, parameters,
TIMESYNC, dock status) against this tree's build and what the scenario and the run imply.

Why: a car flashed last month from another dialect, a parameter changed by hand, a latched
emergency stop or a docked tail each make a run fail mid-way; here each is named with its fix
before anything is armed.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from groundstation.preflight.checklist import Result, bad, check, ok
from groundstation.preflight.limits import Limits
from groundstation.scenario import Robot, Scenario
from protocol.build import BuildId, decode_version

HALL_STATES = ("free", "hooked", "docked")


@dataclass(frozen=True)
class VersionReport:
    """A car's AUTOPILOT_VERSION: flight_sw_version and the two hash prefixes (firmware, dialect)."""

    sw: int
    firmware: str
    dialect: str


@dataclass(frozen=True)
class CarObs:
    car: str
    url: str
    heard: bool
    diagnosis: str | None = None             # why a car that sends frames is not heard (signing)
    version: VersionReport | None = None
    version_error: str | None = None         # the request was refused / not answered
    link_signed: bool = False                # this run signs its frames
    peer_signed: bool = False                # the car's frames arrive signed (it holds a key)
    params: Mapping[str, float] | None = None
    params_error: str | None = None
    estop: bool = False
    hall: int | None = None
    rtts: tuple[float, ...] = ()


@dataclass(frozen=True)
class RunPlan:
    """What the run will do that bears on the car checks."""

    signed: bool
    clear_estop: bool = False
    arm_params: Mapping[str, float] = field(default_factory=dict)   # set on every car when arming
    turning_radius: float = 0.30                                    # m: the compiler's Dubins radius


def car_checks(sc: Scenario, cars: Sequence[CarObs], own: BuildId, plan: RunPlan, lim: Limits) -> list[Result]:
    robots = {r.id: r for r in sc.robots}
    out: list[Result] = []
    for c in cars:
        out.append(_link(c))
        if not c.heard:
            continue
        if drops_unsigned(c, plan):      # the root cause: every request of this run was dropped
            out += [_signing(c, plan), _estop(c, plan), _hall(c)]
            continue
        out += [_build(c, own), _signing(c, plan), _params(sc, robots[c.car], c, plan), _estop(c, plan), _hall(c),
                _timesync(c, lim)]
    out += _unique_sysids([c for c in cars if c.params is not None])
    return out


def drops_unsigned(c: CarObs, plan: RunPlan) -> bool:
    """The car holds a key and this run is unsigned: it drops our requests (unless SIGN_REQUIRE=0)."""
    return c.peer_signed and not plan.signed and (c.params or {}).get("SIGN_REQUIRE") != 0


def _fix_params(c: CarObs, name: str, value: str) -> str:
    return f"`tailbot params --link {c.url} set {name} {value}`"


def _link(c: CarObs) -> Result:
    if c.heard:
        return ok("link", c.car, f"heard on {c.url}")
    if c.diagnosis:
        return bad("link", c.car, "frames arrive but fail the signing check", "heartbeat heard", c.diagnosis)
    return bad("link", c.car, f"no heartbeat on {c.url}", "heartbeat heard",
               "check the radio, the URL and that the car is powered")


def _build(c: CarObs, own: BuildId) -> Result:
    here = f"here {own.version} firmware {own.firmware} dialect {own.dialect}"
    reflash = "reflash the car from this tree with `tailbot flash --port PORT --id N`"
    if c.version is None:
        return bad("build", c.car, f"no AUTOPILOT_VERSION ({c.version_error or 'no answer'})", here,
                   f"the car's firmware predates the version handshake: {reflash}")
    v = c.version
    car = f"car {decode_version(v.sw)} firmware {v.firmware or '-'} dialect {v.dialect or '-'}"
    if v.sw == 0:
        return bad("build", c.car, car + " (no build.json on the car)", here, reflash)
    diffs = []
    if v.dialect != own.dialect:
        diffs.append(f"another dialect (protocol/tailbot.xml {v.dialect or '-'} vs {own.dialect})")
    if own.firmware and v.firmware != own.firmware:
        diffs.append(f"other firmware sources ({v.firmware or '-'} vs {own.firmware})")
    if v.sw != own.sw_version:
        diffs.append(f"version {decode_version(v.sw)} vs {own.version}")
    return check("build", c.car, not diffs, car if not diffs else car + ": " + "; ".join(diffs), here,
                 f"the car was built from another tree: {reflash}")


def _signing(c: CarObs, plan: RunPlan) -> Result:
    require = (c.params or {}).get("SIGN_REQUIRE")
    state = ("signs its frames" if c.peer_signed else "unsigned") + (
        f", SIGN_REQUIRE={require:g}" if require is not None else "")
    if plan.signed:
        if not c.peer_signed:
            return bad("signing", c.car, state, "signed (the run signs)",
                       "the car has no signing key: provision the lab key with `tailbot keys provision` (or "
                       "`tailbot flash`), or run with --no-sign")
        return check("signing", c.car, require != 0, state, "signed, SIGN_REQUIRE=1",
                     "the car accepts unsigned commands: " + _fix_params(c, "SIGN_REQUIRE", "1"))
    if drops_unsigned(c, plan):
        return bad("signing", c.car, "signing mismatch: the car signs its frames (it holds a signing key) and drops "
                   "this run's unsigned requests (parameters, version, TIMESYNC unanswered)",
                   "unsigned (the run is unsigned: --no-sign or no key)",
                   "run with the lab key (drop --no-sign, or --key-file)")
    return ok("signing", c.car, state, "unsigned")


def param_mismatches(sc: Scenario, robot: Robot, c: CarObs, plan: RunPlan, lim: Limits | None = None
                     ) -> list[tuple[str, str]]:
    """(mismatch, fix) for every parameter that does not suit the scenario or the run."""
    lim = lim or Limits()
    p = dict(c.params or {})
    p.update(plan.arm_params)            # what arming will set
    out: list[tuple[str, str]] = []

    def has(*names: str) -> bool:
        return all(n in p for n in names)

    if has("TAIL_LEN") and abs(p["TAIL_LEN"] - robot.tail.length) > lim.tail_tolerance:
        out.append((f"TAIL_LEN {p['TAIL_LEN']:g} m, the scenario's tail is {robot.tail.length:g} m",
                    _fix_params(c, "TAIL_LEN", f"{robot.tail.length:g}") + " (or fix the scenario's tail length)"))
    if has("WHEELBASE", "STEER_MAX") and p["STEER_MAX"] > 0:
        r_min = p["WHEELBASE"] / math.tan(p["STEER_MAX"])
        if r_min > plan.turning_radius + 1e-6:
            need = math.atan(p["WHEELBASE"] / plan.turning_radius)
            set_ = " (set when arming)" if "STEER_MAX" in plan.arm_params else ""
            out.append((f"turns no tighter than {r_min:.3f} m (WHEELBASE {p['WHEELBASE']:g} / tan(STEER_MAX "
                        f"{p['STEER_MAX']:g}{set_})), the plan's paths turn at {plan.turning_radius:g} m",
                        _fix_params(c, "STEER_MAX", f"{math.ceil(need * 100) / 100:g}")
                        + " if the steering reaches it (or fix WHEELBASE)"))
    if has("SPD_MAX", "SPD_STRIKE") and p["SPD_MAX"] < p["SPD_STRIKE"]:
        out.append((f"SPD_MAX {p['SPD_MAX']:g} m/s is below SPD_STRIKE {p['SPD_STRIKE']:g}: strikes would be slower "
                    "than modelled", _fix_params(c, "SPD_MAX", f"{p['SPD_STRIKE']:g}")))
    if has("SPD_MAX", "SPD_DRAG") and p["SPD_MAX"] < p["SPD_DRAG"]:
        out.append((f"SPD_MAX {p['SPD_MAX']:g} m/s is below SPD_DRAG {p['SPD_DRAG']:g}",
                    _fix_params(c, "SPD_MAX", f"{p['SPD_DRAG']:g}")))
    if has("FENCE_ENABLE") and p["FENCE_ENABLE"] == 0:
        out.append(("FENCE_ENABLE 0: the car may leave the arena", _fix_params(c, "FENCE_ENABLE", "1")))
    elif has("FENCE_X", "FENCE_Y"):
        fx, fy = p["FENCE_X"], p["FENCE_Y"]
        places = [(r.id, r.pose[:2]) for r in sc.robots] + [(o.id, o.pose[:2]) for o in sc.objects] + [
            (g.id, g.position) for g in sc.goals]
        outside = [n for n, (x, y) in places if abs(x) > fx or abs(y) > fy]
        if outside:
            need_x = max(abs(x) for _, (x, _y) in places)
            need_y = max(abs(y) for _, (_x, y) in places)
            out.append((f"fence +-{fx:g} x +-{fy:g} m leaves out {', '.join(outside)}",
                        f"{_fix_params(c, 'FENCE_X', f'{max(fx, need_x + 0.1):.2f}')} and "
                        f"{_fix_params(c, 'FENCE_Y', f'{max(fy, need_y + 0.1):.2f}')} (the arena is "
                        f"{sc.arena.size[0]:g} x {sc.arena.size[1]:g} m)"))
    return out


def _params(sc: Scenario, robot: Robot, c: CarObs, plan: RunPlan) -> Result:
    if c.params is None:
        return bad("params", c.car, f"parameters not read ({c.params_error or 'no answer'})", "the whole table",
                   "check the link (the car answers PARAM_REQUEST_LIST)")
    mism = param_mismatches(sc, robot, c, plan)
    if not mism:
        return ok("params", c.car, f"{len(c.params)} parameters suit the scenario")
    return bad("params", c.car, "; ".join(m for m, _ in mism), "TAIL_LEN, STEER_MAX/WHEELBASE, SPD_*, FENCE_*",
               "; ".join(f for _, f in mism))


def _unique_sysids(cars: Sequence[CarObs]) -> list[Result]:
    by: dict[int, list[str]] = {}
    for c in cars:
        if c.params is not None and "SYSID_THISMAV" in c.params:
            by.setdefault(int(c.params["SYSID_THISMAV"]), []).append(c.car)
    out = []
    for sid, names in by.items():
        if len(names) > 1:
            out.append(bad("params", ", ".join(names), f"SYSID_THISMAV {sid} on {len(names)} cars", "unique",
                           "give each car its own system id (`tailbot params --link URL set SYSID_THISMAV N`, "
                           "then reboot it)"))
    return out


def _estop(c: CarObs, plan: RunPlan) -> Result:
    if not c.estop:
        return ok("estop", c.car, "not latched")
    if plan.clear_estop:
        return ok("estop", c.car, "latched; cleared when arming (--clear-estop)")
    return bad("estop", c.car, "latched", "not latched",
               "its emergency stop is latched from an earlier stop; check that the car is safe to move, then rerun "
               "with --clear-estop (the operator's decision to clear it)")


def _hall(c: CarObs) -> Result:
    if c.hall is None:
        return bad("hall", c.car, "no TAILBOT_DOCK_STATUS", "free",
                   "the car does not report its hall sensor: check its firmware (reflash)")
    name = HALL_STATES[c.hall] if 0 <= c.hall < len(HALL_STATES) else str(c.hall)
    return check("hall", c.car, c.hall == 0, name, "free",
                 "the tail end is docked or hooked: undock the tail (and free the hook) before the run, or check the "
                 "hall sensor's thresholds in the board file")


def _timesync(c: CarObs, lim: Limits) -> Result:
    if not c.rtts:
        return bad("timesync", c.car, "no TIMESYNC answer", f"<= {lim.max_rtt * 1000:.0f} ms",
                   "the car does not answer TIMESYNC: check the link (or reflash the firmware)")
    rtt = statistics.median(c.rtts)
    return check("timesync", c.car, rtt <= lim.max_rtt, f"round trip {rtt * 1000:.0f} ms (median of {len(c.rtts)})",
                 f"<= {lim.max_rtt * 1000:.0f} ms",
                 "the link is too slow for pose feedback: check the radio's baud rate, range and interference")

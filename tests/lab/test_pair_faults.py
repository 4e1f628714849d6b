"""The fault matrix of a docked pair on the lab path (issue 30, item 3): `tailbot run` against
`tailbot sim serve --fault-stdin`, one fault injected into a pair phase of the smallest pair task
(tests/lab/scenarios/pair_tow.toml: transit, dock, pair transfer of a three-object cluster).

Why through the whole lab path: a pair fault crosses every layer (firmware failsafes, the links, the
dispatcher's groups, the executive's recovery, the runtime's guards); each is proved where a lab meets
it. Every case must end in success after a recovery, or in both cars stopped within 5 s of the decision
with one clear reason -- never on the idle budget. The fault is injected when the run's own events show
the phase (a script's segment running), not at a fixed time: under the CI suite's load a phase comes
late, and a fault at a fixed time would land elsewhere. docs/interfaces.md, "Fault matrix of a docked
pair", has the table these tests assert.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.fleet.records import read_events
from groundstation.fleet.tlog import heartbeat_gaps, read_tlog
from tests.lab.lab_helpers import Server, run_lab_injecting

SCENARIO = str(Path(__file__).parent / "scenarios" / "pair_tow.toml")
# pytest's limit: sim serve's start (<= 60 s), tailbot run's start and records (<= 30 s), the run's budget
TIMEOUT = 480
BUDGET = TIMEOUT - 60 - 30
STOP_WITHIN = 5.0            # s from the decision to every car's acknowledged stop

# Each case is one lab run of 1.5-4 min (quiet to loaded); the suite's CI runs the reboot and the partner's
# failure (the group logic), the other three are `long` (TAILBOT_LONG=1 or -m long), to keep CI near 15 min.
pytestmark = [pytest.mark.slow, pytest.mark.timeout(TIMEOUT)]


def script_running(car: str, label: str, segment: int):
    """A trigger: `car`'s script of `label` (its newest dispatch) runs segment `segment` or later."""
    def when(events: list[dict]) -> bool:
        sid = next((e["script_id"] for e in reversed(events) if e["kind"] == "dispatch" and e.get("car") == car
                    and e.get("label") == label), None)
        return sid is not None and any(e["kind"] == "script_status" and e.get("car") == car and
                                       e.get("script_id") == sid and e.get("state") == "running" and
                                       e.get("segment", 0) >= segment for e in events)
    return when


def run_case(tmp_path: Path, when, command: str) -> tuple[int, dict, str, float, list[dict]]:
    srv = Server(SCENARIO, "--status-every", "5", fault_stdin=True)
    try:
        # frame_rate: under the suite's load the served camera falls below the preflight's 5 Hz (the machine's
        # load, not the fault under test; the tracking guards still judge every pose's age)
        rc, doc, err, at = run_lab_injecting(srv, SCENARIO, tmp_path / "run", when, command, "--max-time",
                                             str(BUDGET), "--skip-check", "frame_rate", timeout=BUDGET + 30)
    finally:
        src, serr = srv.stop()
        (tmp_path / "serve.stderr").write_text(serr)          # its real-time factor lines, the faults it applied
    assert src == 0, serr[-600:]
    assert at is not None, f"the phase never came: {doc.get('reason')}\n{err[-1500:]}"
    assert "fault command at" in serr, serr[-800:]
    events = read_events(tmp_path / "run" / "events.jsonl")
    # the link never starves, faults or not: the GCS heartbeat kept its rate over the whole run (from link open)
    gaps = heartbeat_gaps(read_tlog(tmp_path / "run" / "run.tlog"))
    assert set(gaps) == {"0", "1"} and all(g["max_gap_s"] <= 0.5 for g in gaps.values()), gaps
    return rc, doc, err, at, events


def assert_clean_end(rc: int, doc: dict, err: str, events: list[dict]) -> str:
    """Success after a recovery, or every car stopped (acknowledged) within 5 s of the decision with
    one reason; never the budget. Returns "recovered" or "stopped"."""
    assert doc.get("stopped_by") != "budget", (doc.get("reason"), err[-2000:])
    if rc == 0:
        assert doc["success"], doc
        assert doc["recoveries"] + doc["replans"] >= 1, ("the fault changed nothing", doc)
        return "recovered"
    assert doc["reason"], doc
    acked = doc.get("stop_acknowledged") or {}
    assert set(acked) == {"r1", "r2"} and all(acked.values()), (doc["reason"], acked, err[-1500:])
    # the decision: a guard's stop_all, or the executive's own `finished` (then every car is disarmed)
    decided = min(e["t"] for e in events if e["kind"] in ("stop_all", "finished"))
    acks = [e["t"] for e in events if e["kind"] == "stop_acknowledged" and e["t"] >= decided]
    assert acks and acks[-1] - decided <= STOP_WITHIN, (decided, acks)
    reasons = {e["reason"] for e in events if e["kind"] == "finished"}
    assert len(reasons) == 1, reasons
    return "stopped"


def interrupted(events: list[dict], at: float, words: tuple[str, ...], within: float) -> dict:
    """The executive's `step_interrupted` naming one of `words` within `within` s of the injection, followed
    by every interrupted car's `resynced` (the recovery: link back, parameters read, re-armed)."""
    hit = next((e for e in events if e["kind"] == "step_interrupted" and e["t"] >= at - 0.5
                and any(w in why for why in e["cars"].values() for w in words)), None)
    assert hit is not None and hit["t"] - at <= within, (at, [e for e in events if e["kind"] == "step_interrupted"])
    back = next((e for e in events if e["kind"] == "resynced" and e["t"] >= hit["t"]), None)
    assert back is not None and set(back["cars"]) == set(hit["cars"]), (hit, back)
    print(f"fault at {at:.1f} s: interrupted after {hit['t'] - at:.1f} s ({hit['cars']}), "
          f"resynced after {back['t'] - at:.1f} s")
    return hit


@pytest.mark.long
def test_tracking_dropout_during_the_dock(tmp_path: Path, micropython: str) -> None:
    """Camera frames stop for 2.5 s while the follower drives its dock approach: the cars' 1 s pose
    timeout holds them, the group fails as tracking lost, the executive re-synchronises and redoes the step."""
    rc, doc, err, at, events = run_case(tmp_path, script_running("r2", "dock", 2), "camera-dropout 2.5")
    interrupted(events, at, ("tracking lost", "pose feedback lost"), 4.0)
    assert_clean_end(rc, doc, err, events)


@pytest.mark.long
def test_one_cars_link_lost_mid_tow(tmp_path: Path, micropython: str) -> None:
    """r2's radio goes silent for 3 s during the pair transfer (less than the ground station's 5 s link
    limit): r2's 1 s GCS failsafe stops it, r1's part fails with its partner; resync, redo."""
    rc, doc, err, at, events = run_case(tmp_path, script_running("r1", "transfer", 2), "link-outage r2 3")
    # the car's failsafe that fires first names it: no GCS heartbeat, or no pose (both stop with the link)
    interrupted(events, at, ("link lost", "link failsafe", "pose feedback lost"), 6.0)
    assert_clean_end(rc, doc, err, events)


def test_a_car_reboot_mid_tow(tmp_path: Path, micropython: str) -> None:
    """r1 power-cycles during the pair transfer: its script is gone, r2's part fails with it; the ground
    station re-arms r1 (resync) and redoes the step from where the cars are."""
    rc, doc, err, at, events = run_case(tmp_path, script_running("r1", "transfer", 2), "reboot r1")
    interrupted(events, at, ("rebooted",), 4.0)
    assert_clean_end(rc, doc, err, events)


@pytest.mark.long
def test_gcs_heartbeat_stall_mid_tow(tmp_path: Path, micropython: str) -> None:
    """No GCS heartbeat reaches either car for 2 s during the pair transfer (poses and commands still
    flow): both cars' 1 s failsafe stops them; the executive sees the failsafe and redoes the step."""
    rc, doc, err, at, events = run_case(tmp_path, script_running("r1", "transfer", 2), "gcs-heartbeat-drop 2")
    texts = [e for e in events if e["kind"] == "statustext" and "no GCS heartbeat" in e.get("text", "")]
    assert {e["car"] for e in texts} == {"r1", "r2"}, texts          # both cars' failsafe fired
    interrupted(events, at, ("link lost", "link failsafe"), 4.0)
    assert_clean_end(rc, doc, err, events)


def test_partners_script_fails_before_the_group_starts(tmp_path: Path, micropython: str) -> None:
    """r1's wheels are blocked during its transit to the dock, while r2's dock part waits for it: r1's
    transit fails, the group can never start and ends at once (no wait for its deadline), r2's part never
    starts, and the executive re-plans from the tracked world."""
    rc, doc, err, at, events = run_case(tmp_path, script_running("r1", "transit", 2), "stall r1 14")
    failed = next(e for e in events if e["kind"] == "script_failed" and e["car"] == "r1" and e["t"] >= at)
    assert failed["label"] == "transit", failed
    dock = next(e for e in events if e["kind"] == "dispatch" and e.get("car") == "r2" and e.get("label") == "dock")
    assert not [e for e in events if e["kind"] == "start" and e.get("car") == "r2"
                and e.get("script_id") == dock["script_id"]], "r2's dock part started without its partner"
    ended = next(e for e in events if e["kind"] in ("step_failed", "step_interrupted") and e["t"] >= failed["t"])
    assert ended["t"] - failed["t"] <= 1.0, (failed, ended)                  # at once, not at a deadline
    assert not [e for e in events if "deadline" in str(e.get("reason", ""))], "a wait ran into its deadline"
    assert_clean_end(rc, doc, err, events)

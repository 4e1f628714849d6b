"""The whole HIL loop under injected faults (`tailbot sim --no-camera`, short runs of the default
scenario): lossy/corrupting radio, a radio outage mid-primitive, a car reboot, blocked wheels and
tracking dropouts. Asserts the robustness properties (stops, resumes, no script runs twice, the
run keeps dispatching), not goal success; bench/reliability.py measures success rates."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from groundstation.fleet.records import read_events
from groundstation.scenario import load_scenario
from hil.faults import plan_from_args
from hil.params import PhysicsParams
from hil.simrun import SimOptions, run_scenario

FS_GCS_TIMEOUT = 1.0


def _run(tmp: Path, name: str, max_time: float, **faults: Any) -> tuple[dict, list[dict]]:
    sc = load_scenario(None)
    plan = plan_from_args(seed=1, **faults)
    res = run_scenario(sc, SimOptions(seed=1, out=str(tmp / name), camera=False, max_time=max_time,
                                      progress=False, faults=plan))
    return res, read_events(Path(res["out_dir"]) / "events.jsonl")


def _kinds(events: list[dict], kind: str, after: float = -1.0) -> list[dict]:
    return [e for e in events if e["kind"] == kind and e["t"] >= after]


def _no_duplicates(res: dict) -> None:
    runs = res["exec_runs"]["r1"]
    assert runs, "the car's journal is empty: nothing ran"
    assert res["duplicate_runs"] == [], f"scripts ran twice: {res['duplicate_runs']}"
    assert all(n == 1 for n in runs.values())
    gs = res["gs_exec_log"]["r1"]
    assert all(runs.get(k) == v for k, v in gs.items()), f"car journal {runs} vs GS exec log {gs}"


def _tlog_retries(path: Path) -> tuple[int, dict[tuple[int, int], int]]:
    """From the run's .tlog: resent COMMAND_LONGs (confirmation > 0) and sends per (script, item seq)."""
    from pymavlink import mavutil

    from groundstation.fleet.link import dialect_name

    conn = mavutil.mavlink_connection(str(path), dialect=dialect_name())
    resent, items, count_seen = 0, {}, 0
    while (m := conn.recv_match()) is not None:
        t = m.get_type()
        if t == "COMMAND_LONG" and m.confirmation > 0:
            resent += 1
        elif t == "MISSION_COUNT":
            count_seen += 1
        elif t == "MISSION_ITEM_INT":
            items[(count_seen, m.seq)] = items.get((count_seen, m.seq), 0) + 1
    return resent, items


@pytest.fixture(scope="module")
def tmp_mod(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("hil")


def test_lossy_corrupting_radio_progresses_without_duplicates(tmp_mod: Path, micropython: str) -> None:
    res, ev = _run(tmp_mod, "loss", 32.0, link_loss=0.2, link_corrupt=0.01)
    st = res["faults"]["radio"]["r1"]
    assert st["to_car"]["lost"] > 0 and st["to_ground"]["lost"] > 0
    assert st["to_car"]["corrupted_bits"] + st["to_ground"]["corrupted_bits"] > 0
    _no_duplicates(res)
    assert len(res["exec_runs"]["r1"]) >= 2, "fewer than 2 scripts started in 32 s at 20 % loss"
    assert _kinds(ev, "script_done"), "no script completes at 20 % loss"
    # the ground station did retransmit (commands with confirmation > 0, repeated mission items),
    # and still no script ran twice (the journal check above)
    resent_cmds, items = _tlog_retries(Path(res["out_dir"]) / "run.tlog")
    assert resent_cmds + sum(n - 1 for n in items.values()) > 0, "no retransmission at 20 % loss?"


def test_duplicated_packets_are_suppressed(tmp_mod: Path, micropython: str) -> None:
    """30 % of air packets arrive twice (both directions): duplicated commands, mission items and
    ACKs must neither start a script twice nor confuse the ground station's request/ack matching."""
    res, ev = _run(tmp_mod, "dup", 24.0, link_duplicate=0.3)
    st = res["faults"]["radio"]["r1"]
    assert st["to_car"]["duplicated"] > 50 and st["to_ground"]["duplicated"] > 50
    _no_duplicates(res)
    assert len(res["exec_runs"]["r1"]) >= 2 and _kinds(ev, "script_done")
    proto = [e for e in _kinds(ev, "script_failed")
             if any(w in e["reason"] for w in ("start failed", "upload failed", "COMMAND_ACK", "never"))]
    assert not proto, f"protocol-level failures under duplication: {proto}"


# The reboot must cut a running script. It was at 25 s, 0.06 s after seed 1's second U2 (23.1-24.9 s on the lab
# HIL, 23.4-25.0 s on the ideal one) ended under the lab profile: the idle car's reboot then showed only as a
# start denied "not armed" (recovered, but not this path). 24 s is mid-strike on both.
REBOOT_T = 24.0


def test_outage_mid_primitive_stops_then_resumes_and_reboot_resyncs(tmp_mod: Path, micropython: str) -> None:
    res, ev = _run(tmp_mod, "outage", 40.0, link_outage=["8:5"], reboot=[f"r1@{REBOOT_T:g}"])
    stop = [s for s in res["faults"]["outage_stops"] if s["car"] == "r1"][0]
    assert stop["speed_at_start"] > 0.05, "the outage did not hit a moving car (scenario changed?)"
    # the firmware commands 0 within FS_GCS_TIMEOUT of the last heartbeat it got (heartbeats go
    # every 0.2 s while armed); the wheels then brake at the physics' acceleration limit
    assert stop["commanded_zero_after_s"] is not None and stop["stopped_after_s"] is not None
    assert stop["commanded_zero_after_s"] <= FS_GCS_TIMEOUT + 0.05, f"failsafe after {stop}"
    pp = PhysicsParams()
    brake = stop["speed_at_zero"] / pp.accel_max + 4 * pp.motor_tau     # slew limit, then the motor lag
    assert stop["stopped_after_s"] <= stop["commanded_zero_after_s"] + brake + 0.05, f"car still rolling: {stop}"
    # resumption after the outage: interrupted, re-synchronised, dispatching again
    inter = _kinds(ev, "primitive_interrupted", 8.0)
    assert inter and inter[0]["t"] < REBOOT_T and "link" in inter[0]["why"]
    assert _kinds(ev, "link_lost", 8.0) and _kinds(ev, "link_restored", 13.0)
    rs = [e for e in _kinds(ev, "resynced") if 13.0 <= e["t"] < REBOOT_T]
    assert rs, "no re-synchronisation after the outage"
    assert [e for e in _kinds(ev, "dispatch", rs[0]["t"]) if e["t"] < REBOOT_T], "no dispatch after the outage"
    # the reboot: detected, re-synchronised (params re-read, re-armed), run continues
    rb = [e for e in inter if e["t"] >= REBOOT_T]
    assert rb and rb[0]["why"] == "car rebooted", f"the reboot at {REBOOT_T} s did not cut a running script: {rb}"
    rs2 = _kinds(ev, "resynced", REBOOT_T)
    assert rs2 and _kinds(ev, "dispatch", rs2[0]["t"]), "no dispatch after the reboot"
    went_on = _kinds(ev, "dispatch", rs2[0]["t"])[0]["t"]          # the first dispatch after the reboot
    rearmed = [e for e in _kinds(ev, "statustext", REBOOT_T) if e["text"] == "armed" and e["t"] <= went_on]
    assert rearmed, "the rebooted car was not re-armed before the run went on"
    from pymavlink import mavutil

    from groundstation.fleet.link import dialect_name

    conn = mavutil.mavlink_connection(str(Path(res["out_dir"]) / "run.tlog"), dialect=dialect_name())
    n_list = 0
    while conn.recv_match(type="PARAM_REQUEST_LIST") is not None:
        n_list += 1
    assert n_list >= 2, "parameters were not re-read after the outage and the reboot"
    assert _kinds(ev, "armed", 0.0)
    _no_duplicates(res)
    assert res["recoveries"] == 2


def test_stall_fails_the_primitive_not_the_run(tmp_mod: Path, micropython: str) -> None:
    res, ev = _run(tmp_mod, "stall", 12.0, stall=["r1@2:6"])
    fails = _kinds(ev, "script_failed", 2.0)
    # whichever comes first: the ground station's stall monitor (no progress for 5 s) or the
    # firmware's own segment timeout (TAILBOT_FAULT code 1)
    assert fails and ("stalled" in fails[0]["reason"] or "fault code 1 " in fails[0]["reason"]), fails
    assert fails[0]["t"] <= 2.0 + 5.0 + 0.5, "stall detected late (monitor stall_after is 5 s)"
    assert _kinds(ev, "dispatch", fails[0]["t"]), "no dispatch after the stall"
    # the only stop-all is the time budget's (the runtime stops every car when the budget is used up)
    assert all("budget" in e["reason"] for e in _kinds(ev, "stop_all")), _kinds(ev, "stop_all")
    _no_duplicates(res)


def test_short_tracking_dropout_aborts_and_retries_the_primitive(tmp_mod: Path, micropython: str) -> None:
    res, ev = _run(tmp_mod, "dropout", 12.0, camera_dropout="5:2")
    # whichever comes first: the ground station's tracking monitor or the car's own pose-loss failsafe
    # (TAILBOT_FAULT code 3: no fresh pose reaches the car; stale poses are never re-sent)
    tl = [e for e in _kinds(ev, "script_failed", 5.0) if "tracking" in e["reason"] or "fault code 3 " in e["reason"]]
    assert tl and tl[0]["t"] <= 5.0 + 1.0 + 0.2, "a 2 s tracking dropout did not abort the running primitive"
    inter = [e for e in _kinds(ev, "primitive_interrupted", 5.0) if e["why"] in ("tracking lost", "pose feedback lost")]
    assert inter, "the dropout was counted as a plan failure, not an interruption"
    again = _kinds(ev, "dispatch", 7.0)
    assert again and again[0]["primitive"] == inter[0]["primitive"], "the same primitive was not retried"
    assert all("budget" in e["reason"] for e in _kinds(ev, "stop_all")), _kinds(ev, "stop_all")
    assert res["faults"]["frames_dropped"] == 100        # 2 s of 50 Hz pose reads
    _no_duplicates(res)


def test_long_tracking_loss_stops_every_car(tmp_mod: Path, micropython: str) -> None:
    res, ev = _run(tmp_mod, "blind", 25.0, camera_dropout="8:12")
    stops = _kinds(ev, "stop_all")
    assert stops and 13.0 <= stops[0]["t"] <= 13.5, "stop-all not sent 5 s into a tracking loss"
    assert _kinds(ev, "emergency_stop")
    assert not res["success"] and "tracking" in res["reason"]
    summary = json.loads((Path(res["out_dir"]) / "summary.json").read_text())
    assert summary["reason"] == res["reason"]


def test_multi_object_run_redoes_the_step_after_a_reboot(tmp_mod: Path, micropython: str) -> None:
    sc = load_scenario("paper_fig4_6")
    res = run_scenario(sc, SimOptions(seed=1, out=str(tmp_mod / "multi"), camera=False, max_time=30.0,
                                      progress=False, faults=plan_from_args(reboot=["r1@8"], seed=1)))
    ev = read_events(Path(res["out_dir"]) / "events.jsonl")
    inter = _kinds(ev, "step_interrupted", 8.0)
    assert inter and inter[0]["cars"] == {"r1": "car rebooted"}
    rs = _kinds(ev, "resynced", inter[0]["t"])
    assert rs and rs[0]["cars"] == ["r1"]
    redo = [e for e in _kinds(ev, "dispatch", rs[0]["t"]) if e.get("step") == inter[0]["step"]]
    assert redo, "the interrupted step was not dispatched again"
    assert res["duplicate_runs"] == [] and all(n == 1 for j in res["exec_runs"].values() for n in j.values())

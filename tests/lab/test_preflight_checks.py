"""The preflight's pure checks: each failure named with its fix, on measured data (no links, no camera)."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from groundstation.errors import BadInput
from groundstation.preflight.camera import CameraObs, camera_checks, scene_checks
from groundstation.preflight.cars import CarObs, RunPlan, VersionReport, car_checks
from groundstation.preflight.checklist import CHECKS, Checklist, parse_skips
from groundstation.preflight.limits import Limits
from groundstation.preflight.runner import judge, run_plan
from groundstation.scenario import load_scenario
from protocol.build import build_identity, decode_version, encode_version
from tests.lab.lab_helpers import ROOT

LIM = Limits()
SC = load_scenario("paper_fig3_9")
OWN = build_identity()
HIL_PARAMS = {"TAIL_LEN": 0.7, "WHEELBASE": 0.16, "STEER_MAX": 0.6, "SPD_MAX": 2.0, "SPD_STRIKE": 1.5,
              "SPD_DRAG": 0.4, "FENCE_ENABLE": 1, "FENCE_X": 2.59, "FENCE_Y": 2.135, "SIGN_REQUIRE": 1,
              "SYSID_THISMAV": 1}


def good_camera() -> CameraObs:
    return CameraObs(source="cam", frame_times=tuple(i / 10 for i in range(15)), window_s=1.5,
                     frame_size=(1920, 1080), calibration_size=(1920, 1080), markers_seen=frozenset({0, 1, 2, 3}),
                     fitted=True, rms_px=0.1, poses={"r1": (-1.5, 1.0, 0.0), "o1": (-1.0, 1.0, 0.0)},
                     ages={"r1": 0.05, "o1": 0.05})


def good_car(**kw: object) -> CarObs:
    base = CarObs("r1", "tcp:127.0.0.1:5760", True, version=VersionReport(OWN.sw_version, OWN.firmware, OWN.dialect),
                  params=dict(HIL_PARAMS), hall=0, rtts=(0.04, 0.05, 0.04))
    return replace(base, **kw)


def failed(results: list, name: str) -> list:
    return [r for r in results if r.name == name and r.failed]


def checklist(cam: CameraObs | None = None, cars: list[CarObs] | None = None, sc=SC, plan: RunPlan | None = None,
              tmp: Path = ROOT) -> Checklist:
    return judge(sc, cars or [good_car()], cam or good_camera(), None, plan or RunPlan(signed=False), LIM,
                 records=tmp, max_time=60, own=OWN)


def test_everything_measured_good_passes() -> None:
    cl = checklist()
    assert cl.passed, cl.lines()
    assert {r.name for r in cl.results} == set(CHECKS)


def test_build_identity_is_stable_and_changes_with_the_sources(tmp_path: Path) -> None:
    import shutil

    assert build_identity() == OWN and len(OWN.firmware) == 8 and len(OWN.dialect) == 8
    assert decode_version(encode_version("1.2.3")) == "1.2.3" and decode_version(0) == "none"
    tree = tmp_path / "tree"
    shutil.copytree(ROOT / "firmware", tree / "firmware", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "protocol", tree / "protocol", ignore=shutil.ignore_patterns("__pycache__"))
    assert build_identity(tree) == OWN
    with open(tree / "firmware" / "control.py", "a") as f:
        f.write("\n# changed\n")
    assert build_identity(tree).firmware != OWN.firmware and build_identity(tree).dialect == OWN.dialect


def test_build_mismatch_names_the_part_that_differs() -> None:
    other = good_car(version=VersionReport(OWN.sw_version, "deadbeef", OWN.dialect))
    [r] = failed(car_checks(SC, [other], OWN, RunPlan(signed=False), LIM), "build")
    assert "other firmware sources (deadbeef vs" in r.measured and "tailbot flash" in r.fix
    dia = good_car(version=VersionReport(OWN.sw_version, OWN.firmware, "0badc0de"))
    [r] = failed(car_checks(SC, [dia], OWN, RunPlan(signed=False), LIM), "build")
    assert "another dialect" in r.measured and "0badc0de" in r.measured
    old = good_car(version=None, version_error="car answered unsupported")
    [r] = failed(car_checks(SC, [old], OWN, RunPlan(signed=False), LIM), "build")
    assert "predates the version handshake" in r.fix
    bare = good_car(version=VersionReport(0, "", ""))
    [r] = failed(car_checks(SC, [bare], OWN, RunPlan(signed=False), LIM), "build")
    assert "no build.json" in r.measured


def test_parameter_mismatches_are_each_named_with_the_command_that_fixes_them() -> None:
    car = good_car(params={**HIL_PARAMS, "TAIL_LEN": 0.5, "STEER_MAX": 0.45, "SPD_MAX": 1.0, "FENCE_Y": 0.5})
    [r] = failed(car_checks(SC, [car], OWN, RunPlan(signed=False), LIM), "params")
    assert "TAIL_LEN 0.5 m, the scenario's tail is 0.7 m" in r.measured
    assert "turns no tighter than 0.331 m" in r.measured and "STEER_MAX 0.49" in r.fix
    assert "SPD_MAX 1 m/s is below SPD_STRIKE 1.5" in r.measured
    assert "leaves out" in r.measured and "FENCE_Y" in r.fix
    assert "tailbot params --link tcp:127.0.0.1:5760 set TAIL_LEN 0.7" in r.fix
    # a multi-object run sets STEER_MAX when arming: the car's own 0.45 is then no mismatch
    multi = run_plan(load_scenario("paper_split"), signed=False)
    assert multi.arm_params == {"STEER_MAX": 0.6}
    ok = good_car(params={**HIL_PARAMS, "STEER_MAX": 0.45})
    assert not failed(car_checks(SC, [ok], OWN, multi, LIM), "params")


def test_duplicate_system_ids_fail() -> None:
    r2 = good_car(car="r2")
    sc = load_scenario("paper_split")
    res = failed(car_checks(sc, [good_car(), r2], OWN, RunPlan(signed=False), LIM), "params")
    assert res and "SYSID_THISMAV 1 on 2 cars" in res[0].measured


@pytest.mark.parametrize(("car", "plan", "words"), [
    (dict(peer_signed=False), RunPlan(signed=True), "has no signing key"),
    (dict(peer_signed=True, params={**HIL_PARAMS, "SIGN_REQUIRE": 0}), RunPlan(signed=True), "SIGN_REQUIRE 1"),
    (dict(peer_signed=True), RunPlan(signed=False), "drop --no-sign"),
])
def test_signing_state_must_be_what_the_run_expects(car: dict, plan: RunPlan, words: str) -> None:
    [r] = failed(car_checks(SC, [good_car(**car)], OWN, plan, LIM), "signing")
    assert words in r.fix


def test_a_car_that_drops_the_runs_unsigned_requests_fails_on_signing_alone() -> None:
    """Its parameters, version and TIMESYNC went unanswered: those are consequences, not findings."""
    car = good_car(peer_signed=True, params=None, version=None, rtts=())
    res = car_checks(SC, [car], OWN, RunPlan(signed=False), LIM)
    assert [r.name for r in res if r.failed] == ["signing"]
    assert "signing mismatch: the car signs its frames" in failed(res, "signing")[0].measured


def test_latched_estop_hall_and_timesync() -> None:
    res = car_checks(SC, [good_car(estop=True, hall=2, rtts=(0.9, 0.8, 1.0))], OWN, RunPlan(signed=False), LIM)
    assert "--clear-estop" in failed(res, "estop")[0].fix
    assert failed(res, "hall")[0].measured == "docked"
    assert "round trip 900 ms" in failed(res, "timesync")[0].measured
    cleared = car_checks(SC, [good_car(estop=True)], OWN, RunPlan(signed=False, clear_estop=True), LIM)
    assert not failed(cleared, "estop")


def test_silent_car_fails_link_with_the_signing_diagnosis() -> None:
    car = CarObs("r1", "tcp:x:1", False, diagnosis="the car signs with another key (4 frames failed the check)")
    res = car_checks(SC, [car], OWN, RunPlan(signed=True), LIM)
    assert [r.name for r in res] == ["link"] and "another key" in res[0].fix


def test_camera_failures() -> None:
    stalled = replace(good_camera(), frame_times=(0.0,), ages={"r1": 1.4, "o1": 1.4})
    res = camera_checks(SC, stalled, LIM) + scene_checks(SC, stalled, LIM, 0.12)
    assert "0.7 Hz" in failed(res, "frame_rate")[0].measured
    assert {r.subject for r in failed(res, "seen")} == {"r1", "o1"}
    wrong = replace(good_camera(), frame_size=(1280, 1024), markers_seen=frozenset({0, 1, 3}), rms_px=4.0)
    res = camera_checks(SC, wrong, LIM)
    assert "recalibrate at 1280x1024" in failed(res, "calibration")[0].fix
    assert "not seen: 2" in failed(res, "markers")[0].measured
    assert "4.00 px" in failed(res, "arena_fit")[0].measured
    scaled = replace(good_camera(), frame_size=(960, 540))
    assert not failed(camera_checks(SC, scaled, LIM), "calibration")
    assert "cable" in camera_checks(SC, CameraObs(error="cannot open camera source"), LIM)[0].fix


def test_outside_the_arena_and_overlap() -> None:
    cam = replace(good_camera(), poses={"r1": (-1.5, 1.0, 0.0), "o1": (2.8, 1.0, 0.0)})
    [r] = failed(scene_checks(SC, cam, LIM, 0.12), "in_arena")
    assert r.subject == "o1" and "past the edge" in r.measured and "move o1 inside" in r.fix
    cam = replace(good_camera(), poses={"r1": (-1.5, 1.0, 0.0), "o1": (-1.4, 1.0, 0.0)})
    res = failed(scene_checks(SC, cam, LIM, 0.12), "overlap")
    assert {r.subject for r in res} == {"r1", "o1"} and "overlaps o1" in res[0].measured


def test_skips_are_by_name_one_at_a_time() -> None:
    assert parse_skips(["params", "hall"]) == {"params", "hall"}
    for bad in (["all"], ["nope"], ["link"], ["camera"]):
        with pytest.raises(BadInput):
            parse_skips(bad)
    cl = checklist(cars=[good_car(params={**HIL_PARAMS, "TAIL_LEN": 0.5}), ])
    assert not cl.passed and cl.failed_names() == ["params"] and "preflight failed (params)" in cl.reason()
    skipped = Checklist.of(cl.results, parse_skips(["params"]))
    assert skipped.passed and skipped.to_json()["skipped"] == ["params"]
    assert not Checklist.of(cl.results, parse_skips(["hall"])).passed


def test_disk_check_fails_when_the_need_exceeds_the_free_space(tmp_path: Path) -> None:
    cl = judge(SC, [good_car()], good_camera(), None, RunPlan(signed=False), replace(LIM, disk_base=10**18),
               records=tmp_path / "new" / "run", max_time=60, own=OWN)
    assert cl.failed_names() == ["disk"] and str(tmp_path) in cl.failures[0].measured


def test_preflight_cli_bad_input_exits_2() -> None:
    for extra, words in ((["--skip-check", "all"], "--skip-check 'all'"), (["--camera-fps", "0"], "--camera-fps")):
        res = subprocess.run([sys.executable, "-m", "groundstation.cli", "preflight", "paper_fig3_9", "--link",
                              "r1=tcp:127.0.0.1:9", "--source", "0", *extra], cwd=ROOT, capture_output=True,
                             text=True, timeout=60)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1 and words in lines[0], res.stderr
    res = subprocess.run([sys.executable, "-m", "groundstation.cli", "run", "paper_fig3_9", "--link",
                          "r1=tcp:127.0.0.1:9", "--source", "0", "--skip-check", "link"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "cannot be skipped" in res.stderr, res.stderr


def test_serve_firmware_build_bad_input_exits_2(tmp_path: Path) -> None:
    bad = tmp_path / "build.json"
    bad.write_text('{"sw": 1}')
    for arg, words in ((str(tmp_path / "missing.json"), "--firmware-build"), (str(bad), "expected keys")):
        res = subprocess.run([sys.executable, "-m", "groundstation.cli", "sim", "serve", "--firmware-build", arg],
                             cwd=ROOT, capture_output=True, text=True, timeout=60)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1 and words in lines[0], res.stderr

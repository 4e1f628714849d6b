"""The `hil` executor: calibration runs through the full HIL loop (MicroPython firmware behind the simulated
radio and a pty, virtual camera + Tracker, scramble drive, Dubins u- from a random start) agree with the
`world` executor (firmware executor in-process on truth poses) measured in the same test.

Tolerances (U1, 3 runs each): x 4 cm, y 3 cm, theta 0.6 rad. Measured on this machine (seed 1): hil x
21.7-24.4 cm, y 11.1-11.5 cm, theta -4.8..-5.25 rad; world 22.2 / 11.4 / -5.18 (README "Fidelity"). The loop
lands a little further (its u- and lead-in start from the tracked pose, the tail is scrambled, pose
fixes are ~70 ms old) and winds a little less."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from calibration.fit import RunRecord, fit_primitive
from calibration.runner import EXECUTORS, ExecutorOptions, load_executor_plugins, run_campaign, run_file_for
from groundstation.cli import main

pytestmark = pytest.mark.micropython


@pytest.mark.timeout(240)
def test_hil_campaign_agrees_with_world(tmp_path, capsys, micropython):
    out = tmp_path / "hil.json"
    rc = main(["calibrate", "primitives", "--primitive", "U1", "--runs", "3", "--sim", "--out", str(out),
               "--jobs", "1", "--json"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err[-600:]
    doc = json.loads(cap.out)
    lines = run_file_for(out, "U1", 1).read_text().splitlines()
    assert json.loads(lines[0])["header"]["executor"] == "hil"          # the --sim default once registered
    hil = [RunRecord.from_json(json.loads(x)) for x in lines[1:]]
    assert doc["used"] == 3 and all(r.ok for r in hil), [r.reason for r in hil]
    for r in hil:                                                        # tracked vs physics truth
        assert r.extra["camera"] is True and r.extra["python"] == "micropython"
        truth = np.array(r.extra["truth_displacement"])
        assert np.all(np.abs(np.array(r.displacement) - truth) <= [1.0, 1.0, 0.05]), (r.displacement, truth)
    world = run_campaign(EXECUTORS["world"](ExecutorOptions("U1")), 3, tmp_path / "w.jsonl", primitive="U1",
                         executor_name="world", jobs=1)
    mh = fit_primitive("U1", hil).model.displacement.mean
    mw = fit_primitive("U1", world.records).model.displacement.mean
    print("hil", mh, "world", mw)
    assert np.all(np.abs(mh - mw) <= [4.0, 3.0, 0.6]), (mh, mw)
    assert mh[2] > np.pi                                                 # file theta: wound clockwise > half a turn


def test_hil_executor_is_picklable_and_checks_its_input():
    from groundstation.errors import BadInput

    load_executor_plugins()
    ex = EXECUTORS["hil"](ExecutorOptions("U2", params={"camera": False, "python": "cpython", "shape": "square"}))
    back = pickle.loads(pickle.dumps(ex))
    assert back == ex and back.camera is False and back.obj.shape == "square" and back.rotation == "cw"
    sc = ex.scenario(np.random.default_rng(4))
    assert sc.objects[0].pose[:2] == (0.0, 0.0) and not sc.goals and "faults" not in (sc.hil or {})
    d = np.hypot(*sc.robots[0].pose[:2])
    assert ex.car_distance[0] <= d <= ex.car_distance[1]
    u0 = EXECUTORS["hil"](ExecutorOptions("U0", params={"u0_d_cm": (5.0, 12.0)}))
    assert u0.u0_d_cm == (5.0, 12.0) and EXECUTORS["hil"](ExecutorOptions("U0")).u0_d_cm == (6.0, 10.0, 14.0)
    with pytest.raises(BadInput, match="no primitive U9"):
        EXECUTORS["hil"](ExecutorOptions("U9"))


@pytest.mark.timeout(240)
def test_u0_calibrated_through_the_loop_gives_a_per_d_model_the_planner_reads(tmp_path, capsys, micropython):
    """U0 (analytic, eq 3.8) through the loop: runs cycle the planned travel d, the fit is the displacement
    per cm of d (session 4: x ≈ 1.56 d, y ≈ −0.35 d), the tail study's L_min is kept."""
    from groundstation.planning.models import load_model

    out = tmp_path / "u0.json"
    base = ["calibrate", "primitives", "--primitive", "U0", "--runs", "3", "--sim", "--no-camera", "--out", str(out),
            "--jobs", "1", "--json"]
    for bad, words in ((["--u0-d", "10"], "at least two different"), (["--u0-d", "10", "10"], "at least two"),
                       (["--u0-d", "6", "-1"], "positive")):
        assert main(base + bad) == 2                          # BadInput: one line, exit 2, nothing run
        assert words in capsys.readouterr().err
    world = ["calibrate", "primitives", "--primitive", "U0", "--runs", "3", "--sim", "--executor", "world",
             "--u0-d", "6", "10", "--out", str(out)]
    assert main(world) == 2 and "--u0-d sets U0's planned travels" in capsys.readouterr().err
    assert not out.exists()
    assert main(base + ["--u0-d", "6", "14"]) == 0
    capsys.readouterr()
    lines = run_file_for(out, "U0", 1).read_text().splitlines()[1:]
    assert [json.loads(x)["extra"]["d_cm"] for x in lines] == [6.0, 14.0, 6.0]
    entry = json.loads(out.read_text())["primitives"]["U0"]
    assert 1.0 < entry["per_d"][0] < 2.5 and abs(entry["per_d"][1]) < 1.0, entry["per_d"]
    assert entry["L_min_cm"] == 20.0 and entry["per_d_range_cm"] == [6.0, 14.0]
    p = load_model(str(out)).primitive("U0")
    assert p.nominal(np.array([0.10]))[0][0] == pytest.approx(0.10 * entry["per_d"][0])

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
    with pytest.raises(BadInput, match="analytic"):
        EXECUTORS["hil"](ExecutorOptions("U0"))
    with pytest.raises(BadInput, match="no primitive U9"):
        EXECUTORS["hil"](ExecutorOptions("U9"))

"""`tailbot run`: bad input exits 2 with one line; a lab-style run against a simulated car over TCP with a
recorded image folder as the camera stops the car when the stream ends and still writes its records."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from groundstation.cli import main
from groundstation.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("link, words", [
    ("r9=tcp:127.0.0.1:5760", "not in the scenario"),
    ("r1=bogus:1", "unknown link URL scheme"),
    ("r1", "expected ID=URL"),
])
def test_bad_links_exit_2(capsys, tmp_path, link, words):
    rc = main(["run", "paper_fig3_9", "--link", link, "--source", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and words in err and "\n" not in err


def test_missing_camera_is_a_clear_error(capsys, tmp_path):
    rc = main(["run", "paper_fig3_9", "--link", "r1=tcp:127.0.0.1:5760", "--source", str(tmp_path / "nope")])
    err = capsys.readouterr().err
    assert rc == 2 and "--source" in err and err.count("\n") == 1    # bad input, caught at parse time


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(180)
def test_run_against_sim_vehicle_stops_when_camera_ends(tmp_path):
    from hil.camera import FolderWriter, VirtualCamera

    sc = load_scenario("paper_fig3_9")
    cam = VirtualCamera(sc, seed=3)
    frames = tmp_path / "frames"
    w = FolderWriter(frames)
    poses = {r.id: r.pose for r in sc.robots} | {o.id: o.pose for o in sc.objects}
    for k in range(90):                                # 3 s at 30 fps of a still scene
        w.write(cam.render(poses), k / 30.0)
    w.close()
    port = _free_port()
    py = "micropython" if (Path(sys.executable).parent / "micropython").exists() else "cpython"
    car = subprocess.Popen([sys.executable, "-m", "hil.vehicle", "--link", f"tcpin:127.0.0.1:{port}", "--id", "1",
                            "--realtime", "--python", py, "--pose", *map(str, sc.robots[0].pose)],
                           cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                assert car.poll() is None and time.monotonic() < deadline, car.stderr.read()[-400:]
                time.sleep(0.05)
        out = tmp_path / "run"
        res = subprocess.run([sys.executable, "-m", "groundstation.cli", "run", "paper_fig3_9", "--link",
                              f"r1=tcp:127.0.0.1:{port}", "--source", str(frames), "--out", str(out), "--json",
                              # `sim vehicle` is a factory-default car (STEER_MAX 0.45 turns wider than the
                              # plan's 0.30 m): the preflight's params check names it; not this test's subject
                              "--skip-check", "params"],
                             cwd=ROOT, capture_output=True, text=True, timeout=150)
    finally:
        car.terminate()
        car.wait(10)
    assert res.returncode == 1, res.stderr[-800:]
    assert res.stdout.strip(), res.stderr[-800:]
    doc = json.loads(res.stdout)
    assert "camera stream ended" in doc["reason"]
    assert set(doc["objects"]) == {"o1"}
    assert abs(doc["objects"]["o1"][0] - (-1.0)) < 0.02        # tracked from the frames
    from pymavlink import mavutil

    from protocol.dialect import ensure_dialect

    ensure_dialect()
    mlog = mavutil.mavlink_connection(str(out / "run.tlog"), dialect="tailbot")
    kinds = set()
    while (m := mlog.recv_match()) is not None:
        kinds.add(m.get_type())
    assert {"HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK"} <= kinds
    events = [json.loads(line)["kind"] for line in (out / "events.jsonl").read_text().splitlines()]
    assert "plan" in events and "armed" in events and "dispatch" in events and "stop_all" in events
    assert json.loads((out / "summary.json").read_text())["success"] is False

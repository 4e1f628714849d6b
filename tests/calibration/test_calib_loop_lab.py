"""The `lab` executor end to end: `tailbot calibrate primitives --link ... --source ... --scenario ...` against
`tailbot sim vehicle --world physics` over TCP (real firmware, pymunk car, chain and object), with a camera
source that renders the vehicle's published truth poses through hil.camera.VirtualCamera (so the real
Tracker runs on frames); plus the lab's bad-input cases (--jobs 2, missing --source, unreachable link)."""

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
from groundstation.tracking import Frame
from hil.inproc import firmware_param_values
from hil.params import PhysicsParams

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = "paper_fig3_9"


class PublishedPoseSource:
    """A camera that sees the vehicle's world: renders the newest line of its --publish-poses file."""

    name = "published-poses"

    def __init__(self, path: Path, scenario, fps: float = 15.0, seed: int = 5) -> None:
        from hil.camera import VirtualCamera

        self.path, self.period = path, 1.0 / fps
        self.cam = VirtualCamera(scenario, seed=seed)
        self.poses: dict = {}
        self._f = None
        self._buf = ""
        self._k = 0
        self._t0 = time.monotonic()
        self._next = self._t0

    def _poll(self) -> None:
        if self._f is None:
            if not self.path.exists():
                return
            self._f = self.path.open()
        self._buf += self._f.read()
        *lines, self._buf = self._buf.split("\n")
        for line in lines[-1:]:
            self.poses = {k: tuple(v) for k, v in json.loads(line)["poses"].items()}

    def read(self) -> Frame | None:
        delay = self._next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        self._next = max(self._next + self.period, time.monotonic())
        self._poll()
        t = time.monotonic() - self._t0                    # capture time: the poses are the newest published
        f = Frame(self._k, t, self.cam.render(self.poses))
        self._k += 1
        return f

    def close(self) -> None:
        if self._f is not None:
            self._f.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(["calibrate", "primitives", *argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_lab_refuses_parallel_runs(capsys, tmp_path):
    rc, _, err = _cli(capsys, "--primitive", "U1", "--runs", "2", "--link", "r1=tcp:127.0.0.1:9", "--source", "0",
                      "--scenario", SCENARIO, "--out", str(tmp_path / "m.json"), "--jobs", "2")
    last = err.strip().splitlines()[-1]              # (a line before it may note that no signing key exists)
    assert rc == 2 and "one car over one link" in last and "--jobs 2" in last
    assert not (tmp_path / "m.U1.s1.runs.jsonl").exists()
    rc, _, err = _cli(capsys, "--primitive", "U1", "--runs", "2", "--link", "r1=tcp:127.0.0.1:9", "--source", "0",
                      "--scenario", SCENARIO, "--out", str(tmp_path / "m.json"), "--scheduler", "tcp://127.0.0.1:1")
    assert rc == 2 and "drop --scheduler" in err


@pytest.mark.parametrize("argv, words", [
    (["--link", "r1=tcp:127.0.0.1:9", "--scenario", SCENARIO], "--source"),
    (["--link", "r1=tcp:127.0.0.1:9", "--source", "0"], "--scenario FILE"),
    (["--link", "r9=tcp:127.0.0.1:9", "--source", "0", "--scenario", SCENARIO], "not in the scenario"),
    (["--link", "r1=tcp:127.0.0.1:9", "--source", "0", "--scenario", SCENARIO, "--key-file", "/nonexistent/k"],
     "cannot read signing key"),
])
def test_lab_bad_input(capsys, tmp_path, argv, words):
    rc, _, err = _cli(capsys, "--primitive", "U1", "--runs", "2", *argv, "--out", str(tmp_path / "m.json"))
    assert rc == 2 and words in err and "\n" not in err.strip()


def test_lab_unreachable_link_is_a_clear_error(capsys, tmp_path, monkeypatch):
    import calibration.lab as labmod

    sc = load_scenario(SCENARIO)
    monkeypatch.setattr(labmod, "open_source", lambda spec: PublishedPoseSource(tmp_path / "none.jsonl", sc))
    port = _free_port()                                   # nothing listens there
    rc, _, err = _cli(capsys, "--primitive", "U1", "--runs", "2", "--link", f"r1=udpin:127.0.0.1:{port}",
                      "--source", "fake", "--scenario", SCENARIO, "--out", str(tmp_path / "m.json"),
                      "--connect-timeout", "1.5")
    assert rc == 2 and "no heartbeat within 2 s from r1" in err and "check the radio, the URL" in err
    lines = (tmp_path / "m.U1.s1.runs.jsonl").read_text().splitlines()
    assert len(lines) == 1 and "header" in lines[0]            # no run was recorded as rejected


@pytest.mark.timeout(150)
def test_lab_campaign_against_sim_vehicle(capsys, tmp_path, monkeypatch):
    import calibration.lab as labmod

    sc = load_scenario(SCENARIO)
    poses = tmp_path / "truth.jsonl"
    monkeypatch.setattr(labmod, "open_source", lambda spec: PublishedPoseSource(poses, sc))
    port = _free_port()
    py = "micropython" if (Path(sys.executable).parent / "micropython").exists() else "cpython"
    data = tmp_path / "car"                     # set the car up as a lab would: `tailbot params set STEER_MAX ...`
    data.mkdir()
    # plus failsafes of 3 s instead of 1 s: on the shared 2-core CI machine the vehicle's physics, its firmware
    # and this ground station compete for the CPU and a loop can stall for a second (measured up to 1.8 s)
    params = {**firmware_param_values(PhysicsParams.from_table(None), 0.06), "FS_GCS_TIMEOUT": 3.0,
              "FS_POSE_TIMEOUT": 3.0}
    (data / "params.json").write_text(json.dumps(params))
    car = subprocess.Popen([sys.executable, "-m", "hil.vehicle", "--link", f"tcpin:127.0.0.1:{port}", "--id", "1",
                            "--data", str(data),
                            "--realtime", "--python", py, "--world", "physics", "--scenario", SCENARIO,
                            "--pose", *map(str, sc.robots[0].pose), "--pose-hz", "0",
                            "--publish-poses", str(poses)],
                           cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        while not poses.exists():
            assert car.poll() is None and time.monotonic() < deadline, car.stderr.read()[-400:]
            time.sleep(0.05)
        out = tmp_path / "lab.json"
        t0 = time.monotonic()
        rc, stdout, err = _cli(capsys, "--primitive", "U1", "--runs", "2", "--link", f"r1=tcp:127.0.0.1:{port}",
                               "--source", "fake", "--scenario", SCENARIO, "--out", str(out), "--json",
                               "--connect-timeout", "10", "--record", str(tmp_path / "rec"))
        wall = time.monotonic() - t0
    finally:
        car.terminate()
        car.wait(10)
    recs = [json.loads(x) for x in (tmp_path / "lab.U1.s1.runs.jsonl").read_text().splitlines()[1:]]
    print(f"lab campaign wall {wall:.1f} s", recs)
    assert [r["run"] for r in recs] == [0, 1], err[-800:]
    good = [r for r in recs if r["ok"]]
    for r in recs:
        if not r["ok"]:          # only a tracking rejection is tolerated (a loaded CI machine stalls the loop)
            assert r["reason"].startswith("tracking failure"), r
    assert good, recs
    for r in good:
        dx, dy, dth = r["displacement"]
        assert 12 < dx < 35 and 0 < dy < 18 and -7 < dth < -3.5, r    # a clockwise drag, as the world measures
    # run 1 starts where run 0 left the object (no reset between lab runs)
    start0, end0, start1 = (recs[k]["extra"][w] for k, w in ((0, "object_start"), (0, "object_end"), (1, "object_start")))
    if end0 is not None:
        assert abs(end0[0] - start0[0]) + abs(end0[1] - start0[1]) > 0.1
        assert abs(start1[0] - end0[0]) < 0.05 and abs(start1[1] - end0[1]) < 0.05
    if len(good) < 2:
        assert rc == 2 and "only 1 good run" in err
        return
    assert rc == 0, err[-800:]
    doc = json.loads(stdout)
    assert doc["used"] == 2 and doc["rejected"] == 0
    assert doc["mean"][2] > 3.5                                        # file theta: a clockwise magnitude
    assert json.loads(out.read_text())["primitives"]["U1"]["samples"] == 2
    events = [json.loads(x)["kind"] for x in next((tmp_path / "rec").glob("**/events.jsonl")).read_text().splitlines()]
    assert {"armed", "scramble", "dispatch", "calibration_run"} <= set(events)


@pytest.mark.parametrize("argv, words", [
    (["--sim", "--executor", "world", "--no-camera"], "--no-camera: only for the hil executor"),
    (["--sim", "--record", "x"], "--record: only for lab runs"),
    (["--sim", "--no-sign"], "--no-sign: only for lab runs"),
    (["--sim", "--key-file", "k"], "--key-file: only for lab runs"),
    (["--sim", "x", "--scenario", SCENARIO], "give only one"),
])
def test_executor_specific_options_are_checked(capsys, tmp_path, argv, words):
    rc, _, err = _cli(capsys, "--primitive", "U1", "--runs", "2", *argv, "--out", str(tmp_path / "m.json"))
    assert rc == 2 and words in err


def test_lab_signing_follows_tailbot_run(tmp_path, monkeypatch):
    """Signed by default like `tailbot run`: --key-file, else the default key; --no-sign opts out."""
    import groundstation.fleet.link as keys  # the one DEFAULT_KEY
    from calibration.lab import _lab_key

    key = bytes(range(32))
    kf = tmp_path / "lab.key"
    kf.write_text(key.hex())
    monkeypatch.setattr(keys, "DEFAULT_KEY", tmp_path / "missing.key")
    assert _lab_key({"key_file": str(kf), "no_sign": False}) == key
    assert _lab_key({"key_file": str(kf), "no_sign": True}) is None
    assert _lab_key(None) is None                                   # no default key: unsigned (and says so)
    monkeypatch.setattr(keys, "DEFAULT_KEY", kf)
    assert _lab_key(None) == key

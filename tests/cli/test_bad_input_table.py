"""Bad input, tried as a new user would: every case exits 2 with exactly one line on stderr, no
traceback, and leaves no run folder behind (issue 21's "Must show" table).

Scenario cases run twice: `tailbot scenarios FILE` (which must not call the file valid) and the
command that would use it (`sim`, `plan`, `track`), which must reject it the same way before any
run folder exists. Flag cases run in-process through `groundstation.cli.main` (an exception that
escaped would fail the test: that is the traceback a user would see); a few run as real
`tailbot` processes to show the exact stderr a user gets.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.cli import main
from groundstation.scenario import scenario_dir

ROOT = Path(__file__).resolve().parents[2]
SINGLE = (scenario_dir() / "paper_fig3_9.toml").read_text()
MULTI = (scenario_dir() / "paper_fig4_6.toml").read_text()


def _sub(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def _single(old: str, new: str) -> str:
    return _sub(SINGLE, old, new)


def _multi(old: str, new: str) -> str:
    return _sub(MULTI, old, new)


OBSTACLE = "size = [5.18, 4.27]\nobstacles = [ { polygon = [[-1.2, 0.8], [-0.8, 0.8], [-0.8, 1.2], [-1.2, 1.2]] } ]"
GOAL_BLOCK = "size = [5.18, 4.27]\nobstacles = [ { polygon = [[0.8, -1.2], [1.2, -1.2], [1.2, -0.8], [0.8, -0.8]] } ]"

# (case id, scenario text, words the one line must contain)
SCENARIOS: list[tuple[str, str, str]] = [
    ("robot-object-same-id", _single('id = "o1"', 'id = "r1"').replace('object = "o1"', 'object = "r1"'),
     "already used by robots[0]"),
    ("goal-object-same-id", _single('id = "g1"', 'id = "o1"').replace('goal = "g1"', 'goal = "o1"'),
     "already used by objects[0]"),
    ("robot-on-its-object", _single("pose = [-1.60, 1.00, 0.0]", "pose = [-1.00, 1.00, 0.0]"), "overlaps robot r1"),
    ("robot-touching-object", _single("pose = [-1.60, 1.00, 0.0]", "pose = [-1.15, 1.00, 0.0]"), "overlaps robot r1"),
    ("robot-through-wall", _single("pose = [-1.60, 1.00, 0.0]", "pose = [-2.55, 1.00, 0.0]"), "arena wall"),
    ("object-through-wall", _single("pose = [-1.00, 1.00, 0.0]", "pose = [-1.00, 2.10, 0.0]"), "arena wall"),
    ("robot-outside-arena", _single("pose = [-1.60, 1.00, 0.0]", "pose = [-9.0, 1.00, 0.0]"), "outside the arena"),
    ("object-in-obstacle", _single("size = [5.18, 4.27]", OBSTACLE), "overlaps arena.obstacles[0]"),
    ("goal-in-obstacle", _single("size = [5.18, 4.27]", GOAL_BLOCK), "inside arena.obstacles[0]"),
    ("goal-outside-arena", _single("position = [1.00, -1.00]", "position = [9.0, -1.0]"), "outside the arena"),
    ("nan-pose", _single("pose = [-1.60, 1.00, 0.0]", "pose = [nan, 1.00, 0.0]"), "finite"),
    ("marker-outside-arena", _single("position = [-2.3, -1.85]", "position = [-3.3, -1.85]"), "outside the arena"),
    ("tag-id-twice", _single("id = 1\n", "id = 0\n"), "tag id 0 is already used"),
    ("unknown-model", _single('model = "paper"', 'model = "papr"'), "planner.model"),
    ("primitive-not-in-model", _single('primitives = ["U0", "U1", "U2"]', 'primitives = ["U0", "U7"]'),
     "'U7' is not in model"),
    ("single-with-formula", SINGLE.replace("[task]", '[task]\nformula = "forall o. AT(o, g1)"'), "task.formula"),
    ("physics-typo", SINGLE + "\n[hil.physics]\nmu_objct = 0.5\n", "hil.physics.mu_objct: unknown parameter 'mu_objct'"
     " (did you mean 'mu_object'?)"),
    ("physics-negative", SINGLE + "\n[hil.physics]\nmu_object = -0.5\n", "hil.physics.mu_object"),
    ("physics-dt", SINGLE + "\n[hil.physics]\ndt = 0.5\n", "hil.physics.dt"),
    ("radio-typo", SINGLE + "\n[hil.radio]\nbaudrate = 57600\n", "hil.radio.baudrate"),
    ("fault-unknown", SINGLE + "\n[hil.faults]\nlink_los = 0.1\n", "hil.faults.link_los"),
    ("fault-probability", SINGLE + "\n[hil.faults]\nlink_loss = 3\n", "hil.faults.link_loss"),
    ("fault-unknown-car", SINGLE + '\n[hil.faults]\nreboots = ["r9@10"]\n', "unknown car 'r9'"),
    ("camera-typo", SINGLE + "\n[hil.camera]\nnoize = 2.0\n", "hil.camera.noize"),
    ("hil-unknown-table", SINGLE + "\n[hil.physic]\nmu_object = 0.5\n", "did you mean 'physics'?"),
    ("malformed-toml", SINGLE.replace("[task]", "[task"), "not valid TOML"),
    ("unknown-key", _single("size = [5.18, 4.27]", "size = [5.18, 4.27]\nsise = 1"),
     "arena.sise: unknown key (did you mean 'size'?)"),
    ("formula-syntax", _multi('formula = "forall o. PINK(o) & CYLINDER(o) -> AT(o, g1)"',
                              'formula = "forall o. PINK(o) &"'), "task.formula"),
    ("formula-label", _multi('formula = "forall o. PINK(o) & CYLINDER(o) -> AT(o, g1)"',
                             'formula = "forall o. RED(o) -> AT(o, g1)"'), "unknown label 'RED'"),
    ("formula-goal", _multi('formula = "forall o. PINK(o) & CYLINDER(o) -> AT(o, g1)"',
                            'formula = "forall o. AT(o, g7)"'), "unknown goal 'g7'"),
    ("objects-overlap", _multi("pose = [1.60, 0.60, 0.0]", "pose = [1.25, 0.62, 0.0]"), "overlaps object o3"),
    ("robots-overlap", _multi("pose = [-0.50, -2.00, 0.00]", "pose = [-0.45, 1.95, 0.00]"), "overlaps robot r1"),
]


def _command_for(text: str, path: Path, out: Path) -> list[str]:
    """The later step that would use the file: sim (single), plan multi (multi)."""
    if 'kind = "multi"' in text:
        return ["plan", "multi", str(path)]
    return ["sim", str(path), "--no-camera", "--python", "cpython", "--out", str(out)]


def _one_line(capsys) -> str:
    cap = capsys.readouterr()
    err = cap.err
    assert "Traceback" not in err and "Traceback" not in cap.out
    assert err.endswith("\n") and err.count("\n") == 1, err
    return err


def _no_run_folder(tmp_path: Path, out: Path | None) -> None:
    """Neither the default runs/ nor the --out folder exists (not even empty)."""
    assert not (tmp_path / "runs").exists()
    if out is not None:
        assert not out.exists(), sorted(p.name for p in out.iterdir())


@pytest.mark.parametrize("name, text, words", SCENARIOS, ids=[c[0] for c in SCENARIOS])
def test_bad_scenario(tmp_path, monkeypatch, capsys, name, text, words):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    assert main(["scenarios", str(path)]) == 2
    err = _one_line(capsys)
    assert words in err and str(path) in err
    if name != "malformed-toml":
        assert re.search(rf"{re.escape(str(path))}:\d+: ", err), err        # file:line: key: reason
    out = tmp_path / "out"
    assert main(_command_for(text, path, out)) == 2
    assert _one_line(capsys) == err                                      # the same reason, the same line
    _no_run_folder(tmp_path, out)


def _existing_file(tmp: Path) -> str:
    (tmp / "afile").write_text("x")
    return str(tmp / "afile")


def _nonempty_dir(tmp: Path) -> str:
    (tmp / "full").mkdir()
    (tmp / "full" / "x").write_text("x")
    return str(tmp / "full")


def _empty_tlog(tmp: Path) -> str:
    (tmp / "empty.tlog").write_bytes(b"")
    return str(tmp / "empty.tlog")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


T = "{tmp}"
# (case id, argv with {tmp} for the test's folder, words the one line must contain)
FLAGS: list[tuple[str, list[str], str]] = [
    ("sim-seed-negative", ["sim", "--seed", "-1"], "--seed"),
    ("sim-seed-word", ["sim", "--seed", "abc"], "not an integer"),
    ("sim-seed-float", ["sim", "--seed", "1.5"], "--seed"),
    ("sim-seed-huge", ["sim", "--seed", "99999999999"], "out of range"),
    ("sim-max-time-negative", ["sim", "--max-time", "-3"], "--max-time"),
    ("sim-max-time-nan", ["sim", "--max-time", "nan"], "finite"),
    ("sim-max-time-inf", ["sim", "--max-time", "inf"], "finite"),
    ("sim-link-loss", ["sim", "--link-loss", "1.5"], "--link-loss"),
    ("sim-link-corrupt", ["sim", "--link-corrupt", "-0.1"], "--link-corrupt"),
    ("sim-link-duplicate", ["sim", "--link-duplicate", "x"], "--link-duplicate"),
    ("sim-outage-form", ["sim", "--link-outage", "3"], "START:DURATION"),
    ("sim-outage-negative", ["sim", "--link-outage", "5:-1"], "--link-outage"),
    ("sim-camera-dropout", ["sim", "--camera-dropout", "2"], "--camera-dropout"),
    ("sim-reboot-form", ["sim", "--reboot", "r1"], "CAR@T"),
    ("sim-stall-time", ["sim", "--stall", "r1@x"], "--stall"),
    ("sim-model-unknown", ["sim", "--model", "nosuch"], "model 'nosuch' not found"),
    ("sim-python", ["sim", "--python", "pypy"], "--python"),
    ("sim-out-file", ["sim", "--out", "@file"], "is a file"),
    ("sim-out-nonempty", ["sim", "--out", "@full"], "not empty"),
    ("sim-unknown-scenario", ["sim", "no_such_scenario"], "not found"),
    ("sim-unknown-flag", ["sim", "--sed", "3"], "unrecognized"),
    ("plan-seed-negative", ["plan", "single", "paper_fig3_9", "--seed", "-1"], "--seed"),
    ("plan-plot-missing-dir", ["plan", "single", "paper_fig3_9", "--plot", "/nonexistent/dir/x.png"],
     "/nonexistent/dir does not exist"),
    ("plan-plot-is-dir", ["plan", "single", "paper_fig3_9", "--plot", T], "is a folder"),
    ("plan-plot-format", ["plan", "single", "paper_fig3_9", "--plot", "{tmp}/plan.xyz"], "cannot write a .xyz image"),
    ("plan-nodes", ["plan", "single", "paper_fig3_9", "--nodes", "1"], "--nodes"),
    ("plan-particles", ["plan", "single", "paper_fig3_9", "--particles", "0"], "--particles"),
    ("plan-multi-plot", ["plan", "multi", "paper_fig4_6", "--plot", "/nonexistent/x.png"], "--plot"),
    ("plan-multi-time-limit", ["plan", "multi", "paper_fig4_6", "--time-limit", "nan"], "finite"),
    ("plan-no-what", ["plan"], "required"),
    ("track-source-missing", ["track", "--source", "/nonexistent/frames", "--scenario", "paper_fig3_9"],
     "does not exist"),
    ("track-max-frames", ["track", "--source", T, "--scenario", "paper_fig3_9", "--max-frames", "-1"],
     "--max-frames"),
    ("track-fps", ["track", "--source", T, "--scenario", "paper_fig3_9", "--fps", "0"], "--fps"),
    ("track-annotate-dir", ["track", "--source", T, "--scenario", "paper_fig3_9", "--annotate", "/nonexistent/a.mp4"],
     "--annotate"),
    ("run-source-missing", ["run", "paper_fig3_9", "--link", "r1=tcp:127.0.0.1:9", "--source", "/nonexistent/cam",
                            "--out", "{tmp}/o"], "does not exist"),
    ("run-link-car", ["run", "paper_fig3_9", "--link", "r7=tcp:127.0.0.1:9", "--source", T, "--out", "{tmp}/o"],
     "not in the scenario"),
    ("run-link-url", ["run", "paper_fig3_9", "--link", "r1=tcp:nowhere", "--source", T, "--out", "{tmp}/o"],
     "HOST:PORT"),
    ("run-connect-timeout", ["run", "paper_fig3_9", "--link", "r1=tcp:127.0.0.1:9", "--source", T,
                             "--connect-timeout", "-1"], "--connect-timeout"),
    ("run-max-time", ["run", "paper_fig3_9", "--link", "r1=tcp:127.0.0.1:9", "--source", T, "--max-time", "0"],
     "--max-time"),
    ("run-out-nonempty", ["run", "paper_fig3_9", "--link", "r1=tcp:127.0.0.1:9", "--source", T, "--out", "@full"],
     "not empty"),
    ("calibrate-camera-out", ["calibrate", "camera", "--images", T, "--out", "/nonexistent/cam.yaml"],
     "/nonexistent does not exist"),
    ("vehicle-trace", ["sim", "vehicle", "--link", "tcpin:127.0.0.1:@port", "--trace", "/nonexistent/t.jsonl"],
     "--trace"),
    ("run-seed", ["run", "paper_fig3_9", "--link", "r1=tcp:127.0.0.1:9", "--source", T, "--seed", "-4"], "--seed"),
    ("log-empty", ["log", "@empty"], "is empty"),
    ("log-missing", ["log", "/nonexistent/run.tlog"], "does not exist"),
    ("log-folder", ["log", T], "is a folder"),
    ("params-url", ["params", "--link", "bogus:1:2"], "scheme"),
    ("params-sysid", ["params", "--link", "tcp:127.0.0.1:9", "--sysid", "0"], "--sysid"),
    ("params-timeout", ["params", "--link", "tcp:127.0.0.1:9", "--timeout", "-1"], "--timeout"),
    ("vehicle-pose-outside", ["sim", "vehicle", "--link", "tcpin:127.0.0.1:@port", "--pose", "99", "0", "0"],
     "would not fit inside"),
    ("vehicle-pose-nan", ["sim", "vehicle", "--link", "tcpin:127.0.0.1:@port", "--pose", "nan", "0", "0"], "finite"),
    ("vehicle-id", ["sim", "vehicle", "--link", "tcpin:127.0.0.1:@port", "--id", "0"], "--id"),
    ("dialect-target", ["dialect", "install", "--target", "/nonexistent/v20"], "not a folder"),
    ("keys-show-missing", ["keys", "show", "--key-file", "/nonexistent/k.key"], "cannot read signing key"),
]


def _argv(argv: list[str], tmp: Path) -> list[str]:
    out = []
    for a in argv:
        a = a.replace("{tmp}", str(tmp))
        a = {"@file": _existing_file, "@full": _nonempty_dir, "@empty": _empty_tlog}.get(a, lambda t, a=a: a)(tmp)
        out.append(a.replace("@port", str(_free_port())))
    return out


@pytest.mark.parametrize("name, argv, words", FLAGS, ids=[c[0] for c in FLAGS])
def test_bad_flag(tmp_path, monkeypatch, capsys, name, argv, words):
    monkeypatch.chdir(tmp_path)
    args = _argv(argv, tmp_path)
    assert main(args) == 2
    err = _one_line(capsys)
    assert words in err
    assert "usage:" not in err                                             # argparse's usage only with --help
    _no_run_folder(tmp_path, tmp_path / "o")


def test_help_still_shows_usage(capsys):
    assert main(["sim", "--help"]) == 0
    assert "usage: tailbot sim" in capsys.readouterr().out


def test_at_least_forty_cases():
    assert len(SCENARIOS) + len(FLAGS) >= 40 and len(SCENARIOS) >= 30


@pytest.mark.parametrize("argv, words", [
    (["sim", "--seed", "-1"], "argument --seed: -1 is out of range"),
    (["sim", "--seed", "abc"], "argument --seed: 'abc' is not an integer"),
    (["plan", "single", "paper_fig3_9", "--plot", "/nonexistent/dir/x.png"], "/nonexistent/dir does not exist"),
])
def test_real_process_one_line(tmp_path, argv, words):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "groundstation.cli", *argv], capture_output=True, text=True,
                       cwd=tmp_path, env=env, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and words in r.stderr and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []                                   # no runs/ folder


# Failures that can only be seen after a run folder exists (the scenario's cars, the link's heartbeat):
# the new runtime (the integrator's) creates the folder only once the run has really started.
LATE = [
    ("sim-reboot-unknown-car", ["sim", "--reboot", "r9@3", "--out", "{tmp}/o"], 2),
    ("sim-stall-unknown-car", ["sim", "--stall", "r9@3", "--out", "{tmp}/o"], 2),
]


@pytest.mark.parametrize("name, argv, code", LATE, ids=[c[0] for c in LATE])
def test_late_failure_leaves_no_half_folder(tmp_path, monkeypatch, capsys, name, argv, code):
    monkeypatch.chdir(tmp_path)
    assert main(_argv(argv, tmp_path)) == code
    _one_line(capsys)
    _no_run_folder(tmp_path, tmp_path / "o")


def test_run_without_heartbeat_leaves_no_half_folder(tmp_path, monkeypatch, capsys):
    import json

    monkeypatch.chdir(tmp_path)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)                                          # accepts, never speaks MAVLink
    port = srv.getsockname()[1]
    import cv2
    import numpy as np

    (tmp_path / "frames").mkdir()
    cv2.imwrite(str(tmp_path / "frames" / "0000.png"), np.zeros((48, 64), np.uint8))
    try:
        rc = main(["run", "paper_fig3_9", "--link", f"r1=tcp:127.0.0.1:{port}", "--source", str(tmp_path / "frames"),
                   "--connect-timeout", "1", "--no-sign", "--out", str(tmp_path / "o")])
    finally:
        srv.close()
    assert rc == 1
    out = tmp_path / "o"
    if out.exists() and any(out.iterdir()):
        assert json.loads((out / "summary.json").read_text())["started"] is False

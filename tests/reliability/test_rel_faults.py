"""FaultPlan parsing/validation (scenario table and CLI flags) and the FaultInjector's timing, on a
stand-in orchestrator (no processes), plus the CLI's exit code 2 for bad fault flags."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from groundstation.errors import BadInput
from hil.faults import CarFault, FaultInjector, FaultPlan, Window, plan_from_args, plan_from_table
from hil.radio import RadioLink, RadioParams

ROOT = Path(__file__).resolve().parents[2]


def test_args_parse() -> None:
    p = plan_from_args(0.2, 0.01, ["20:5", "40:1.5"], "0.1", ["r1@30"], ["r1@12", "r2@3:2"], seed=4)
    assert (p.link_loss, p.link_corrupt, p.camera_dropout, p.seed) == (0.2, 0.01, 0.1, 4)
    assert p.link_outages == (Window(20.0, 5.0), Window(40.0, 1.5))
    assert (p.reboots[0].car, p.reboots[0].t) == ("r1", 30.0)
    assert [(s.car, s.t, s.duration) for s in p.stalls] == [("r1", 12.0, 5.0), ("r2", 3.0, 2.0)]
    d = plan_from_args(link_duplicate=0.3)
    assert d.radio(RadioParams()).duplicate == 0.3 and plan_from_table({"link_duplicate": 0.1}).link_duplicate == 0.1
    w = plan_from_args(camera_dropout="10:3")
    assert w.camera_outages == (Window(10.0, 3.0),) and w.camera_dropout == 0.0
    assert FaultPlan().empty and not p.empty


@pytest.mark.parametrize("kw, words", [
    ({"link_loss": 1.5}, "--link-loss"), ({"link_loss": float("nan")}, "--link-loss"),
    ({"link_corrupt": -0.1}, "--link-corrupt"), ({"link_outage": ["20"]}, "START:DURATION"),
    ({"link_outage": ["20:0"]}, "> 0"), ({"link_outage": ["nan:1"]}, "finite"),
    ({"reboot": ["r1"]}, "CAR@T"), ({"reboot": ["r1@-3"]}, ">= 0"), ({"stall": ["r1@2:x"]}, "CAR@T[:DURATION]"),
    ({"camera_dropout": "lots"}, "--camera-dropout"), ({"camera_dropout": "2"}, "probability"),
])
def test_bad_args(kw: dict, words: str) -> None:
    with pytest.raises(BadInput, match=words.replace("[", r"\[").replace("]", r"\]")):
        plan_from_args(**kw)


def test_table_errors_name_file_line_and_key(tmp_path: Path) -> None:
    f = tmp_path / "s.toml"
    f.write_text("name = 'x'\n[hil.faults]\nlink_loss = 0.1\nreboots = ['r1@nan']\n")
    with pytest.raises(BadInput) as e:
        plan_from_table({"link_loss": 0.1, "reboots": ["r1@nan"]}, f)
    assert str(e.value).startswith(f"{f}:4: hil.faults.reboots")
    with pytest.raises(BadInput, match=r":3: hil.faults.link_los: unknown fault"):
        f.write_text("[hil.faults]\n\nlink_los = 0.1\n")
        plan_from_table({"link_los": 0.1}, f)
    with pytest.raises(BadInput, match="list of"):
        plan_from_table({"link_outages": 5})
    p = plan_from_table({"camera_dropout": [[1, 2]], "stalls": [{"car": "r1", "t": 3}], "reboots": []})
    assert p.camera_outages == (Window(1.0, 2.0),) and p.stalls[0].duration == 5.0
    with pytest.raises(BadInput, match="hil.faults.reboots: unknown car 'r7'"):
        plan_from_table({"reboots": ["r7@1"]}).check_cars(["r1"])


def test_merge_and_radio_mapping() -> None:
    table = plan_from_table({"link_loss": 0.1, "link_outages": [[5, 1]]})
    cli = plan_from_args(link_corrupt=0.01, link_outage=["9:2"], seed=3)
    m = table.merged(cli)
    assert m.link_loss == 0.1 and m.link_corrupt == 0.01 and len(m.link_outages) == 2 and m.seed == 3
    rp = m.radio(RadioParams(outages=((1.0, 0.5),)))
    assert rp.loss == 0.1 and rp.outages == ((1.0, 0.5), (5.0, 1.0), (9.0, 2.0))
    # per-packet corruption P on a 32-byte frame: measured over many frames
    link = RadioLink(rp.__class__(bit_error_rate=rp.bit_error_rate, latency=0, jitter=0), seed=1)
    frames = [bytes(32)] * 20000
    hit = 0
    for k, f in enumerate(frames):
        link.to_car(f, k * 0.01)
        hit += link.deliver_to_car(k * 0.01 + 0.5) != f
    assert 0.007 < hit / len(frames) < 0.013


class _World:
    def __init__(self) -> None:
        self.cars = {"r1": SimpleNamespace(v_motor=1.0), "r2": SimpleNamespace(v_motor=1.0)}
        self.cmds: list[tuple] = []

    def set_command(self, rid: str, speed: float, steer: float, hook: int = 0) -> None:
        self.cmds.append((rid, speed))


def test_injector_reboots_stalls_and_frames_on_time() -> None:
    world = _World()
    reboots: list[str] = []
    orch = SimpleNamespace(world=world, reboot=reboots.append, actuators={}, radios={})
    msgs: list[str] = []
    plan = FaultPlan(reboots=(CarFault("r2", 1.0),), stalls=(CarFault("r1", 0.5, 1.0),),
                     link_outages=(Window(0.2, 0.3),), camera_dropout=0.25, seed=9)
    inj = FaultInjector(plan, orch, msgs.append)
    for k in range(100):
        t = k * 0.02
        inj.before_step(t)
        world.set_command("r1", 0.7, 0.1)
        world.set_command("r2", 0.7, 0.1)
        if 0.5 <= t < 1.5:
            assert world.cmds[-2] == ("r1", 0.0) and world.cars["r1"].v_motor == 0.0
        elif t >= 1.5:
            assert world.cmds[-2] == ("r1", 0.7)
        assert world.cmds[-1] == ("r2", 0.7)
    assert reboots == ["r2"]
    assert sum("FAULT" in m for m in msgs) == 5       # outage on/off, stall on/off, reboot
    drops = [not inj.frame_ok(k / 30) for k in range(3000)]
    assert 0.22 < sum(drops) / 3000 < 0.28
    inj2 = FaultInjector(plan, orch)
    assert drops == [not inj2.frame_ok(k / 30) for k in range(3000)], "dropout is not reproducible for a seed"


def test_cli_bad_fault_flag_exits_2() -> None:
    r = subprocess.run([sys.executable, "-m", "groundstation.cli", "sim", "--no-camera", "--link-loss", "1.5"],
                       cwd=str(ROOT), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--link-loss" in r.stderr and "probability" in r.stderr
    r = subprocess.run([sys.executable, "-m", "groundstation.cli", "sim", "--no-camera", "--reboot", "r9@3"],
                       cwd=str(ROOT), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "unknown car 'r9'" in r.stderr

"""Tail guideline (Kim 2017 eqs 4.13-4.16) against hand calculations."""

from __future__ import annotations

import argparse
import json
import math

import pytest

from calibration.tail import (
    Item,
    TailRobot,
    check_pair,
    check_single,
    cluster_perimeter,
    guideline,
    register,
    shape_perimeter,
)
from groundstation.errors import BadInput

# The dissertation's robot: 70 cm / 35 g chain, mu_t 0.5952; object r 7.5 cm, 30 g, mu_o 0.6655.
# Hand calculation (g = 9.81):
#   F_t = 0.5952 * 0.035 * 9.81 = 0.204362 N          F_o = 0.6655 * 0.030 * 9.81 = 0.195856 N per object
#   d_o(1) = 2 pi 0.075 = 0.471239 m; two touching discs: 4r + 2 pi r = 0.771239 m
#   three: 6r + 2 pi r = 0.921239; four (rhombus): 8r + 2 pi r = 1.071239; five: 10r + 2 pi r = 1.221239
OBJ = Item(0.030, 2 * math.pi * 0.075)
ROBOT = TailRobot(force=1.0, length=0.70, mass=0.035, mu=0.5952, kappa=0.0, extent=0.10)


def test_forces_and_perimeters_by_hand():
    c = check_single(ROBOT, [OBJ], 0.6655)
    assert c.force_tail == pytest.approx(0.204362, abs=1e-6)
    assert c.force_objects == pytest.approx(0.195856, abs=1e-6)
    for k, d in zip(range(1, 6), (0.471239, 0.771239, 0.921239, 1.071239, 1.221239), strict=True):
        assert cluster_perimeter([OBJ] * k) == pytest.approx(d, abs=1e-6)


def test_c1_c2_and_capacities_by_hand():
    # C1, k objects: 4.13 needs 1.0 >= 0.204362 + 0.195856 k  -> k <= 4.06
    #                4.14 needs 0.70 >= d_o(k) + 0.10          -> k = 1 only (0.571 ok, 0.871 not)
    # C2: F = 2.0, F_t = 0.408724 -> k <= 8.12; L = 1.40 >= d_o(k) + 0.20 -> d_o(4) = 1.071 ok, d_o(5) = 1.221 not
    g = guideline(ROBOT, ROBOT, [OBJ], 0.6655)
    assert (g.capacity_single, g.capacity_pair) == (1, 4)
    assert g.single.holds and g.pair.holds
    two = check_single(ROBOT, [OBJ, OBJ], 0.6655)
    assert two.force_ok and not two.length_ok and not two.holds
    five = check_pair(ROBOT, ROBOT, [OBJ] * 5, 0.6655)
    assert five.force_ok and not five.length_ok
    # admissible length: [d_o + d_r, (F_r - F_o) / (mu_t m_t g)] = [0.571239, 0.804144 / 0.291946 = 2.754429]
    assert g.single_range == pytest.approx((0.571239, 2.754429), abs=1e-5)
    # pair, each tail: [(0.471239 + 0.2) / 2, (2 - 0.195856) / (2 * 0.291946)] = [0.335619, 3.089862]
    assert g.pair_range == pytest.approx((0.335619, 3.089862), abs=1e-5)
    assert g.toml() == "[task]\ncapacity = { single = 1, pair = 4 }\n"


def test_weak_robot_force_limits_and_pair_uses_weaker_force():
    weak = TailRobot(force=0.45, length=0.70, mass=0.035, mu=0.5952, extent=0.10)
    # 0.45 >= 0.204362 + 0.195856 (k = 1) ok; k = 2 needs 0.596 -> capacity 1 by force
    assert guideline(weak, weak, [OBJ], 0.6655).capacity_single == 1
    strong = TailRobot(force=5.0, length=0.70, mass=0.035, mu=0.5952, extent=0.10)
    c = check_pair(strong, weak, [OBJ], 0.6655)
    assert c.force_robot == pytest.approx(0.9)              # "double the weaker robot's force"
    # single: 0.35 < 0.400218; pair: 0.70 >= 0.408724 + 0.195856 = 0.604580
    too_weak = TailRobot(force=0.35, length=0.70, mass=0.035, mu=0.5952, extent=0.10)
    g = guideline(too_weak, too_weak, [OBJ], 0.6655)
    assert g.capacity_single == 0 and g.capacity_pair >= 1 and 'mode = "pair"' in g.toml()


def test_curvature_eqs_4_15_and_4_16():
    stiff = TailRobot(force=10, length=0.70, mass=0.035, kappa=0.12)    # 2 pi 0.12 = 0.753982 > 0.70
    assert not check_single(stiff, [OBJ], 0.6655).curvature_ok
    soft = TailRobot(force=10, length=0.70, mass=0.035, kappa=0.10)     # 0.628319 <= 0.70
    assert check_single(soft, [OBJ], 0.6655).curvature_ok
    # 4.16: L_i = 0.7, L_j = 0.3 -> w = 0.7, 0.3; 2 pi (0.7*0.10 + 0.3*0.40) = 2 pi 0.19 = 1.193805 > 1.0
    short = TailRobot(force=10, length=0.30, mass=0.015, kappa=0.40)
    c = check_pair(soft, short, [OBJ], 0.6655)
    assert c.curvature_length == pytest.approx(1.193805, abs=1e-6) and not c.curvature_ok


def test_shape_perimeters():
    assert shape_perimeter("cylinder", 0.075) == pytest.approx(0.471239, abs=1e-6)
    assert shape_perimeter("square", 0.1) == pytest.approx(4 * 0.1 * math.sqrt(2))
    assert shape_perimeter("triangle", 0.1) == pytest.approx(3 * 0.1 * math.sqrt(3))
    with pytest.raises(BadInput, match="shape"):
        shape_perimeter("blob", 0.1)


def _cli(argv):
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_json_and_toml(tmp_path, capsys):
    snip = tmp_path / "cap.toml"
    assert _cli(["tail", "--force", "1.0", "--robot-extent", "0.1", "--object", "0.030:0.471239",
                 "--toml", str(snip), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["capacity"] == {"single": 1, "pair": 4}
    assert doc["single"]["holds"] and doc["single"]["force_tail"] == pytest.approx(0.204362, abs=1e-6)
    assert snip.read_text() == "[task]\ncapacity = { single = 1, pair = 4 }\n"
    assert _cli(["tail", "--force", "1.0", "--scenario", "paper_fig3_9"]) == 0
    assert "C1 (one robot) with all 1 object(s): holds" in capsys.readouterr().out


def test_default_robot_extent_is_the_shipped_cars_hook_reach(capsys):
    """Without --robot-extent the guideline keeps the measured d_r: a 7.5 cm cylinder (0.471 m round) needs
    >= 0.60 m alone; d_r = 0 (a point robot) admitted 0.47 m, a tail that never hooks in the HIL."""
    from calibration.tail import car_extent
    from groundstation.mocct.recipes import HOOK_REACH, hook_min_tail

    assert car_extent() == HOOK_REACH == pytest.approx(0.13)
    assert _cli(["tail", "--force", "4.0", "--object", "0.030:0.471239", "--tail-length", "0.5", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["single"]["extent"] == pytest.approx(0.13) and not doc["single"]["length_ok"]
    assert doc["single_length_range_m"][0] == pytest.approx(hook_min_tail(0.471239))
    assert doc["capacity"]["single"] == 0
    assert _cli(["tail", "--force", "4.0", "--object", "0.030:0.471239", "--tail-length", "0.5",
                 "--robot-extent", "0", "--json"]) == 0
    point = json.loads(capsys.readouterr().out)
    assert point["single"]["length_ok"] and point["single_length_range_m"][0] == pytest.approx(0.471239)


@pytest.mark.parametrize("argv,match", [
    (["--force", "-1", "--object", "0.03:0.47"], "--force"),
    (["--force", "1", "--object", "0.03"], "MASS:PERIMETER"),
    (["--force", "1"], "no objects"),
    (["--force", "1", "--object", "0.03:0.47", "--tail-length", "0"], "--tail-length"),
])
def test_cli_bad_inputs(argv, match):
    with pytest.raises(BadInput, match=match):
        _cli(["tail", *argv])


def test_through_the_tailbot_cli(capsys):
    from groundstation.cli import main

    assert main(["calibrate", "tail", "--force", "-1", "--object", "0.03:0.47"]) == 2
    assert "--force is -1.0" in capsys.readouterr().err
    assert main(["calibrate", "tail", "--force", "1", "--object", "0.03:0.471239", "--robot-extent", "0.1",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["capacity"] == {"single": 1, "pair": 4}

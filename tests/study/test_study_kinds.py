"""The study kinds beyond `tailbot sim`: primitive runs (Table 3.1) and multi-object planning (chapter 4)."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from groundstation.errors import BadInput
from hil.study.engine import run_study
from hil.study.spec import load_study, parse_study
from hil.study.summary_plan import summarise_plan
from hil.study.summary_primitive import summarise_primitive

ROOT = Path(__file__).resolve().parents[2]

PRIM = """schema = 1
name = "prim"
kind = "primitive"
scenario = "paper_fig3_9"
trials = 2
seed = 1
[[axis.cell]]
label = "U1 world"
primitive = "U1"
executor = "world"
reference = { x_mean = 26.9, y_mean = 5.23 }
[[axis.cell]]
label = "U2 world star"
primitive = "U2"
executor = "world"
shape = "star"
mass = 23
"""

PLAN = """schema = 1
name = "plan"
kind = "plan_multi"
trials = 2
seed = 4
[[axis.algorithm]]
label = "exact"
algorithm = "exact"
time_limit = 20
[[axis.algorithm]]
label = "ons"
algorithm = "ons"
[[axis.instance]]
label = "rand4"
random = { n = 4, m = 2 }
[[axis.instance]]
label = "f2"
scenario = "paper_f2"
reference = { ons_time_s = 26.4, ons_expanded = 517 }
"""

PLAN_FIELDS = ("cell", "trial", "seed", "instance", "finished", "expanded", "cost", "lower_bound", "steps",
               "final_sites")
PRIM_FIELDS = ("cell", "trial", "seed", "success", "displacement", "theta_file", "distance", "robot_end")


def _norm(records: list[dict], fields: tuple[str, ...]) -> list[tuple]:
    return [tuple(json.dumps(r.get(k), sort_keys=True) for k in fields) for r in records]


def test_shipped_kind_studies_parse() -> None:
    t = load_study("table3_1")
    assert t.kind == "primitive" and len(t.cells) == 14
    assert {c.params["primitive"] for c in t.cells} == {"U1", "U2"}
    assert {c.params.get("shape") for c in t.cells} == {None, "triangle", "square", "star", "cylinder"}
    m = load_study("mocct")
    assert m.kind == "plan_multi" and len(m.cells) == 44
    assert m.cells[0].label == "exact / fig4_6 single" and m.cells[0].params["mode"] == "single"


def test_primitive_cell_repeats_the_calibration_campaign(tmp_path: Path) -> None:
    """Run k of a cell is run k of `tailbot calibrate primitives --executor world --seed 1`, and the
    summary puts the dissertation's figure beside it; jobs 1 and 2 give the same runs."""
    from calibration.runner import EXECUTORS, ExecutorOptions, run_seed

    study = parse_study(tomllib.loads(PRIM), "prim.toml")
    serial = run_study(study, tmp_path / "j1", jobs=1)
    two = run_study(study, tmp_path / "j2", jobs=2)
    assert len(serial) == 4 and all(r["success"] for r in serial), serial
    assert _norm(serial, PRIM_FIELDS) == _norm(two, PRIM_FIELDS)
    campaign = EXECUTORS["world"](ExecutorOptions(primitive="U1", scenario="paper_fig3_9", model="paper"))
    rec = campaign(1, run_seed(1, 1))
    assert serial[1]["seed"] == run_seed(1, 1)
    assert serial[1]["displacement"] == [round(v, 3) for v in rec.displacement]
    assert serial[1]["theta_file"] == pytest.approx(-rec.displacement[2], abs=1e-4)    # U1 is "cw"
    cells = summarise_primitive(study, serial)
    u1 = cells[0]
    assert u1["measured"] == 2 and 15 < u1["x_cm"]["mean"] < 35
    assert u1["x_ratio"] == pytest.approx(u1["x_cm"]["mean"] / 26.9, abs=1e-3)
    assert u1["within_20pct"] == (abs(u1["distance_ratio"] - 1) <= 0.2)
    assert "x_ratio" not in cells[1] and cells[1]["shape"] == "star"     # no reference, no ratio


def test_plan_cells_deterministic_and_ratio_against_exact(tmp_path: Path) -> None:
    from distributed import LocalCluster

    study = parse_study(tomllib.loads(PLAN), "plan.toml")
    serial = run_study(study, tmp_path / "j1", jobs=1)
    two = run_study(study, tmp_path / "j2", jobs=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = run_study(study, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert len(serial) == 8 and all(r["finished"] for r in serial), serial
    assert _norm(serial, PLAN_FIELDS) == _norm(two, PLAN_FIELDS) == _norm(dask, PLAN_FIELDS)
    rand = [r["instance"] for r in serial if r["cell"] == "exact / rand4"]
    assert rand == ["random-n4-m2-s4", "random-n4-m2-s5"]          # trial k plans the instance of seed + k
    cells = {c["cell"]: c for c in summarise_plan(study, serial)}
    assert cells["exact / rand4"]["vs_exact"] == {"matched": 2, "median": 1.0, "max": 1.0, "optimal": 2}
    ons = cells["ons / rand4"]["vs_exact"]
    assert ons["matched"] == 2 and ons["median"] >= 1.0 - 1e-9       # exact is optimal
    assert cells["ons / f2"]["reference"] == {"time_s": 26.4, "expanded": 517.0}
    assert cells["exact / f2"]["reference"] == {}                    # the figure is ONS's only


def test_plan_over_budget_is_recorded_not_failed(tmp_path: Path) -> None:
    text = PLAN.replace("time_limit = 20", "time_limit = 0.05").replace('"paper_f2"', '"paper_f3"')
    study = parse_study(tomllib.loads(text), "plan.toml")
    recs = [r for r in run_study(study, tmp_path / "o", jobs=1) if r["cell"] == "exact / f2"]
    assert recs and all(r["ok"] and not r["finished"] and r["cost"] is None for r in recs)
    assert all("time limit" in r["reason"] for r in recs)
    cell = next(c for c in summarise_plan(study, recs) if c["cell"] == "exact / f2")
    assert cell["finished"] == 0 and cell["time_median_s"] is None


@pytest.mark.parametrize(("text", "words"), [
    ("name='x'\nkind='lab'\nscenario='s'\n[[axis.a]]\nlabel='l'\n", "kind"),
    ("name='x'\nkind='primitive'\nscenario='paper_fig3_9'\n[[axis.a]]\nlabel='l'\n", "names no primitive"),
    ("name='x'\nkind='primitive'\nscenario='s'\n[[axis.a]]\nlabel='l'\nprimitive='U7'\n", "primitive"),
    ("name='x'\nkind='primitive'\nscenario='s'\n[[axis.a]]\nlabel='l'\nprimitive='U1'\nshape='disc'\n", "shape"),
    ("name='x'\nkind='primitive'\nscenario='s'\n[[axis.a]]\nlabel='l'\nprimitive='U1'\nmass=-3\n", "mass"),
    ("name='x'\nkind='primitive'\nscenario='s'\n[[axis.a]]\nlabel='l'\nprimitive='U1'\nexecutor='lab'\n", "executor"),
    ("name='x'\nkind='primitive'\nscenario='s'\n[[axis.a]]\nlabel='l'\nprimitive='U1'\nalgorithm='ons'\n",
     "unknown key for kind 'primitive'"),
    ("name='x'\nkind='primitive'\nscenario='s'\n[[axis.a]]\nlabel='l'\nprimitive='U1'\nreference={time_mean=3}\n",
     "reference"),
    ("name='x'\nkind='plan_multi'\n[[axis.a]]\nlabel='l'\nalgorithm='dfs'\nscenario='paper_f2'\n", "algorithm"),
    ("name='x'\nkind='plan_multi'\n[[axis.a]]\nlabel='l'\nalgorithm='ons'\n", "no instance"),
    ("name='x'\nkind='plan_multi'\n[[axis.a]]\nlabel='l'\nalgorithm='ons'\nrandom={m=2}\n", "random"),
    ("name='x'\nkind='plan_multi'\n[[axis.a]]\nlabel='l'\nalgorithm='ons'\nrandom={n=4.5}\n", "random.n"),
    ("name='x'\nkind='plan_multi'\n[[axis.a]]\nlabel='l'\nalgorithm='ons'\nscenario='paper_f2'\nmode='all'\n", "mode"),
])
def test_bad_kind_entries_name_the_key(text: str, words: str) -> None:
    with pytest.raises(BadInput, match=words):
        parse_study(tomllib.loads(text), "s.toml")


def test_cli_plan_study_writes_table_and_plot(tmp_path: Path) -> None:
    f = tmp_path / "plan.toml"
    f.write_text(PLAN.replace("trials = 2", "trials = 1"))
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "groundstation.cli", "study", str(f), "--out", str(out), "--json"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-800:]
    doc = json.loads(res.stdout)
    assert [c["cell"] for c in doc["cells"]] == ["exact / rand4", "exact / f2", "ons / rand4", "ons / f2"]
    md = (out / "summary.md").read_text()
    assert "| ons / f2 |" in md and "[26.4]" in md and "[517]" in md
    assert (out / "plan_times.png").stat().st_size > 1000


def test_plan_study_resumes_and_extends_without_recomputing(tmp_path: Path) -> None:
    from hil.study.engine import TRIALS_FILE, with_trials

    study = parse_study(tomllib.loads(PLAN.replace('"paper_f2"', '"paper_f2b"')), "plan.toml")
    out = tmp_path / "o"
    run_study(with_trials(study, 1), out, jobs=1)
    first = (out / TRIALS_FILE).read_text().splitlines()
    recs = run_study(study, out, jobs=1)                    # --trials 2 later: only the new trials run
    lines = (out / TRIALS_FILE).read_text().splitlines()
    assert len(first) == 4 and lines[:4] == first and len(lines) == 8
    assert sorted(r["trial"] for r in recs) == [0, 0, 0, 0, 1, 1, 1, 1]

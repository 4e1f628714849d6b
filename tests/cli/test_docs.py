"""docs/ stays true to the code: every key the readers accept and every flag the parsers take is
documented, and nothing documented is stale."""

from __future__ import annotations

import argparse
import inspect
import re
from dataclasses import fields
from pathlib import Path

import pytest

from groundstation.cli import build_parser
from groundstation.scenario import KEYS

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


def _doc(name: str) -> str:
    return (DOCS / name).read_text(encoding="utf-8")


def _documented_rows(text: str) -> set[str]:
    """First-column `keys` of the Markdown tables."""
    return set(re.findall(r"^\| `([^`]+)` \|", text, re.M))


def _scenario_keys() -> set[str]:
    return {f"{table}.{k}" if table else k for table, keys in KEYS.items() for k in keys}


def _hil_keys() -> set[str]:
    from hil.camera import VirtualCamera
    from hil.faults import KNOWN_KEYS
    from hil.params import PhysicsParams
    from hil.radio import RadioParams

    return ({f"hil.physics.{f.name}" for f in fields(PhysicsParams)}
            | {f"hil.radio.{f.name}" for f in fields(RadioParams)}
            | {f"hil.faults.{k}" for k in KNOWN_KEYS}
            | {f"hil.camera.{k}" for k in VirtualCamera.HIL_KEYS})


def test_every_scenario_key_the_loader_accepts_is_documented():
    rows = _documented_rows(_doc("scenario.md"))
    missing = (_scenario_keys() | _hil_keys()) - rows
    assert not missing, f"add to docs/scenario.md: {sorted(missing)}"


def test_no_documented_scenario_key_is_stale():
    stale = _documented_rows(_doc("scenario.md")) - _scenario_keys() - _hil_keys()
    assert not stale, f"docs/scenario.md documents keys the loader rejects: {sorted(stale)}"


def test_every_hil_table_is_documented():
    from hil.scenario_checks import HIL_TABLES

    text = _doc("scenario.md")
    assert all(f"`hil.{t}`" in text for t in HIL_TABLES)


def _model_keys() -> set[str]:
    from groundstation.planning import model_file, models

    readers = (models.parse_model, models._primitive, models._geometry, models._displacement, models._waypoint,
               model_file.parse_model_file, model_file._parse_entry, model_file._displacement,
               model_file._robot_end, model_file._table)
    src = "".join(inspect.getsource(f) for f in readers)
    keys = set(re.findall(r"\.(?:num|matrix|cov|count)\(\w+, \"(\w+)\"", src))
    keys |= set(re.findall(r"\.get\(\"(\w+)\"", src)) | set(re.findall(r"\"(\w+)\" (?:not )?in [pe]\b", src))
    for group in re.findall(r"for \w+ in \(([^)]*)\)", src):
        keys |= set(re.findall(r"\"(\w+)\"", group))
    keys |= set(models._GEOMETRY_KEYS)
    return keys


def test_every_model_file_key_the_reader_takes_is_documented():
    text = _doc("model-file.md")
    keys = _model_keys()
    assert {"turning_radius_cm", "mean", "cov", "L_min_cm", "wind_turns", "timeout_s"} <= keys   # the scan works
    missing = {k for k in keys if not re.search(rf"`(?:[a-z_]+\.)?{re.escape(k)}`", text)}
    assert not missing, f"add to docs/model-file.md: {sorted(missing)}"


def _parsers() -> dict[str, argparse.ArgumentParser]:
    """'sim', 'plan single', ... -> parser (every command below the top level)."""
    out: dict[str, argparse.ArgumentParser] = {}

    def walk(p: argparse.ArgumentParser, name: str) -> None:
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for k, sp in a.choices.items():
                    out[f"{name} {k}".strip()] = sp
                    walk(sp, f"{name} {k}".strip())

    walk(build_parser(), "")
    from groundstation import cli_args
    from hil import vehicle

    vp = cli_args.Parser(prog="tailbot sim vehicle")
    vehicle.add_arguments(vp)
    out["sim vehicle"] = vp
    return out


def _section(text: str, command: str) -> str:
    m = re.search(rf"^### `tailbot {re.escape(command)}\b.*?(?=^### |\Z)", text, re.M | re.S)
    assert m, f"docs/cli.md has no section for tailbot {command}"
    return m.group(0)


DOCUMENTED = ["sim", "sim vehicle", "plan single", "plan multi", "track", "run", "scenarios", "log", "dialect",
              "params", "keys", "flash"]


@pytest.mark.parametrize("command", DOCUMENTED)
def test_every_flag_is_documented(command):
    parsers = _parsers()
    text = _doc("cli.md")
    sec = _section(text, command.split()[0] if command == "keys" else command)
    targets = [p for name, p in parsers.items() if name == command or (command == "keys" and name.startswith("keys "))]
    assert targets
    flags = {s for p in targets for a in p._actions for s in a.option_strings if s.startswith("--") and s != "--help"}
    missing = {f for f in flags if f"`{f}`" not in sec and not re.search(rf"`{re.escape(f)}[ `/]", sec)}
    assert not missing, f"docs/cli.md, tailbot {command}: document {sorted(missing)}"


def test_every_command_has_a_section():
    text = _doc("cli.md")
    top = {name.split()[0] for name in _parsers()}
    for name in top:
        _section(text, name)


def test_sim_json_keys_are_documented(sim_run):
    sec = _section(_doc("cli.md"), "sim")
    missing = {k for k in sim_run if f"`{k}`" not in sec}
    assert not missing, f"docs/cli.md, tailbot sim JSON: document {sorted(missing)}"


def test_log_json_keys_are_documented(sim_tlog, tmp_path):
    import json

    from tests.cli.conftest import tailbot

    doc = json.loads(tailbot("log", str(sim_tlog), "--json", cwd=tmp_path).stdout)
    sec = _section(_doc("cli.md"), "log")
    missing = {k for k in doc if f"`{k}`" not in sec}
    assert not missing, f"docs/cli.md, tailbot log JSON: document {sorted(missing)}"


def test_readme_points_into_the_repository():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "CONTRACTS.md" not in readme
    for target in re.findall(r"\]\(((?:docs)/[^)#]+)\)", readme) + ["docs/README.md"]:
        assert (ROOT / target).is_file(), target
    index = _doc("README.md")
    for target in re.findall(r"\]\(([^)#]+\.md)\)", index):
        assert (DOCS / target).is_file(), target

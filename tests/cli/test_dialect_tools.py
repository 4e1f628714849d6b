"""Standard MAVLink tools read a `tailbot sim` tlog: `tailbot dialect install` + pymavlink's mavlogdump.py.

The dialect is installed into a copy of pymavlink (a symlink farm whose dialects/v20 folder is real),
so the test never writes into the shared environment; mavlogdump.py runs from that copy without
any of our code on its path, exactly as a lab's own tooling would.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from tests.cli.conftest import tailbot as _tailbot


def _farm(tmp: Path) -> Path:
    """tmp/pymavlink: every entry symlinked to the installed pymavlink except dialects/v20 (real, of links)."""
    import pymavlink

    src = Path(pymavlink.__file__).resolve().parent
    dst = tmp / "pymavlink"
    dst.mkdir()
    for entry in src.iterdir():
        if entry.name != "dialects":
            (dst / entry.name).symlink_to(entry)
    (dst / "dialects").mkdir()
    for entry in (src / "dialects").iterdir():
        if entry.name != "v20":
            (dst / "dialects" / entry.name).symlink_to(entry)
    (dst / "dialects" / "v20").mkdir()
    for entry in (src / "dialects" / "v20").iterdir():
        if entry.name not in ("tailbot.py", "tailbot.xml", "__pycache__"):
            (dst / "dialects" / "v20" / entry.name).symlink_to(entry)
    return dst


def _mavlogdump(farm: Path, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "MAVLINK_DIALECT")}
    env["PYTHONPATH"] = str(farm.parent)           # only pymavlink (the copy); none of Tailbot's code
    return subprocess.run([sys.executable, str(farm / "tools" / "mavlogdump.py"), *args], capture_output=True,
                          text=True, env=env, timeout=300, cwd=farm.parent)


def test_mavlogdump_decodes_tailbot_messages_after_install(sim_tlog, tmp_path):
    farm = _farm(tmp_path)
    v20 = farm / "dialects" / "v20"
    before = _mavlogdump(farm, "--dialect", "tailbot", "--types", "TAILBOT_SCRIPT_STATUS", str(sim_tlog))
    assert before.returncode != 0                  # what a lab saw before: no such dialect

    r = _tailbot("dialect", "install", "--target", str(v20), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (v20 / "tailbot.py").is_file() and (v20 / "tailbot.xml").is_file()
    assert _tailbot("dialect", "status", "--target", str(v20), cwd=tmp_path).returncode == 0

    out = _mavlogdump(farm, "--dialect", "tailbot", "--types", "TAILBOT_SCRIPT_STATUS", str(sim_tlog))
    assert out.returncode == 0, out.stderr[-2000:]
    lines = [ln for ln in out.stdout.splitlines() if "TAILBOT_SCRIPT_STATUS" in ln]
    assert len(lines) > 10 and "UNKNOWN" not in out.stdout
    assert all("script_id" in ln and "n_segments" in ln for ln in lines)
    assert any("state : 3" in ln for ln in lines)  # TAILBOT_SCRIPT_DONE: some script finished

    every = _mavlogdump(farm, "--dialect", "tailbot", "--format", "json", str(sim_tlog))
    types = {json.loads(ln)["meta"]["type"] for ln in every.stdout.splitlines() if ln.startswith("{")}
    assert {"TAILBOT_POSE", "TAILBOT_SCRIPT_STATUS", "HEARTBEAT", "MISSION_ITEM_INT"} <= types
    assert not any(t.startswith("UNKNOWN") for t in types)


def test_install_into_a_missing_folder_is_bad_input(tmp_path):
    r = _tailbot("dialect", "install", "--target", str(tmp_path / "nope"), cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "not a folder" in r.stderr
    assert _tailbot("dialect", "status", "--target", str(tmp_path), cwd=tmp_path).returncode == 1


def test_log_names_commands_and_faults(sim_tlog, tmp_path):
    r = _tailbot("log", str(sim_tlog), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "MAV_CMD_COMPONENT_ARM_DISARM (400)" in r.stdout and "TAILBOT_CMD_SCRIPT_START (31050)" in r.stdout
    assert "TAILBOT_CMD_SCRIPT_START:accepted" in r.stdout
    s = json.loads(_tailbot("log", str(sim_tlog), "--json", cwd=tmp_path).stdout)
    assert s["command_names"]["31050"] == "TAILBOT_CMD_SCRIPT_START" and s["commands"]["31050"] >= 1
    for f in s["faults"]:
        assert f["name"].startswith("TAILBOT_FAULT_")


def test_log_fault_names_from_the_dialect():
    from groundstation.commands.log import enum_name, named

    assert enum_name("TAILBOT_FAULT_CODE", 2) == "TAILBOT_FAULT_LINK_LOST"
    assert enum_name("TAILBOT_FAULT_CODE", 11) == "TAILBOT_FAULT_INTERNAL"
    assert enum_name("MAV_CMD", 185) == "MAV_CMD_DO_FLIGHTTERMINATION"
    assert enum_name("TAILBOT_FAULT_CODE", 200) == "200"          # unknown values stay numbers
    s = named({"commands": {"400": 2}, "command_acks": {"400:accepted": 2},
               "faults": [{"t": 1.0, "sysid": 1, "code": 4, "detail": 0}],
               "scripts": {"3": {"sysid": 1, "state": "aborted", "segment": 1, "n_segments": 4, "reason": 4}}})
    assert s["faults"][0]["name"] == "TAILBOT_FAULT_ESTOP"
    assert s["scripts"]["3"]["reason_name"] == "TAILBOT_FAULT_ESTOP"
    assert s["command_acks_named"] == {"MAV_CMD_COMPONENT_ARM_DISARM:accepted": 2}

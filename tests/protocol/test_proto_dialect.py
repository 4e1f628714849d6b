"""Dialect generation (mavgen, cache, mavutil registration), malformed XML errors, and the
staleness of the committed protocol/messages.py."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import tokenize
from pathlib import Path

import pytest

from protocol import codec, dialect, generate, messages

ROOT = Path(__file__).resolve().parent.parent.parent


def test_messages_py_is_not_stale():
    assert generate.render() == generate.OUT_PATH.read_text(), "run: python -m protocol.generate"


def test_messages_py_matches_pymavlink_bindings(mav_mod):
    names = set(generate.MESSAGE_NAMES) | set(generate.ON_REQUEST_NAMES) | {n for n in messages.IDS if n.startswith("TAILBOT_")}
    assert names == set(messages.IDS)
    assert {"TAILBOT_POSE", "TAILBOT_SCRIPT_STATUS", "TAILBOT_DOCK_STATUS", "TAILBOT_FAULT",
            "TAILBOT_EXEC_LOG"} <= names
    for msgid, (name, crc_extra, wire_len, fmt, fnames, _alens) in messages.MESSAGES.items():
        cls = mav_mod.mavlink_map[msgid]
        assert cls.msgname == name
        assert cls.crc_extra == crc_extra
        assert cls.unpacker.size == wire_len
        assert cls.unpacker.format == fmt
        assert list(fnames) == list(cls.ordered_fieldnames)
    for const in ("TAILBOT_CMD_SCRIPT_START", "TAILBOT_CMD_SCRIPT_ABORT", "TAILBOT_SEG_HEADER", "TAILBOT_SEG_LINE",
                  "MAV_CMD_COMPONENT_ARM_DISARM", "MAV_TYPE_GROUND_ROVER", "TAILBOT_END_TIME", "MAV_RESULT_DENIED"):
        assert getattr(messages, const) == getattr(mav_mod, const)
    assert (messages.TAILBOT_CMD_SCRIPT_START, messages.TAILBOT_SEG_LINE, messages.TAILBOT_SEG_HEADER) == (
        31050, 31000, 31020)


def test_board_files_avoid_cpython_only_syntax():
    for name in ("codec.py", "messages.py", "script.py"):
        path = ROOT / "protocol" / name
        text = path.read_text()
        assert "import typing" not in text and "from typing" not in text and "from __future__" not in text
        with path.open("rb") as fh:
            for tok in tokenize.tokenize(fh.readline):
                assert tok.type != getattr(tokenize, "FSTRING_START", -1), "%s:%d f-string" % (name, tok.start[0])
                if tok.type == tokenize.STRING:
                    assert not re.match(r"^[rRbBuU]*[fF]", tok.string), "%s:%d f-string" % (name, tok.start[0])


def test_mavutil_connection_with_tailbot_dialect(mav_mod):
    from pymavlink import mavutil

    old = mavutil.current_dialect
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    rx = tx = None
    try:
        rx = mavutil.mavlink_connection("udpin:127.0.0.1:%d" % port, dialect="tailbot")
        tx = mavutil.mavlink_connection("udpout:127.0.0.1:%d" % port, dialect="tailbot", source_system=5)
        assert rx.mav.__module__ == "pymavlink.dialects.v20.tailbot"
        tx.mav.tailbot_pose_send(7, 1.0, 2.0, 0.5, 0, 0, 0, 1, 1)
        m = rx.recv_match(type="TAILBOT_POSE", blocking=True, timeout=5)
        assert m is not None and m.x == 1.0 and m.get_srcSystem() == 5
        # a frame built by our codec goes through mavutil unchanged
        tx.write(codec.Packer(6, 1).pack("TAILBOT_FAULT", time_boot_ms=9, code=4, detail=-3))
        f = rx.recv_match(type="TAILBOT_FAULT", blocking=True, timeout=5)
        assert f is not None and (f.code, f.detail, f.get_srcSystem()) == (4, -3, 6)
    finally:
        for c in (rx, tx):
            if c is not None:
                c.close()
        mavutil.set_dialect(old)


def test_fresh_process_generates_into_cache_and_import_hook_works(tmp_path):
    env = dict(os.environ, TAILBOT_CACHE=str(tmp_path), PYTHONPATH=str(ROOT))
    code = ("import protocol.dialect\n"
            "import pymavlink.dialects.v20.tailbot as t\n"
            "print(t.MAVLINK_MSG_ID_TAILBOT_POSE, t.__file__)\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    msgid, path = out.stdout.split()
    assert msgid == "53000" and Path(path).is_relative_to(tmp_path)
    assert Path(path).parent.name == "dialect-" + dialect.cache_key()
    mtime = Path(path).stat().st_mtime_ns
    again = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0 and Path(path).stat().st_mtime_ns == mtime  # reused, not regenerated
    assert not list((ROOT / "protocol").glob("tailbot.py"))


def _broken(tmp_path: Path, old: str, new: str) -> tuple[Path, int]:
    text = dialect.XML_PATH.read_text()
    assert old in text
    line = text[:text.index(old)].count("\n") + 1
    p = tmp_path / "bad.xml"
    p.write_text(text.replace(old, new, 1))
    return p, line


@pytest.mark.parametrize("old,new", [
    ('<field type="float" name="x" units="m">', '<field type="float" name="x" units="m"'),   # syntax
    ('<field type="float" name="theta"', '<field type="flaot" name="theta"'),                 # bad type
    ('<message id="53002" name="TAILBOT_DOCK_STATUS">', '<message name="TAILBOT_DOCK_STATUS">'),  # no id
])
def test_malformed_xml_names_file_and_line(tmp_path, old, new):
    bad, line = _broken(tmp_path, old, new)
    with pytest.raises(dialect.DialectError) as exc:
        dialect.generate(bad, tmp_path / "out.py")
    msg = str(exc.value)
    assert "bad.xml:" in msg
    reported = int(msg.split("bad.xml:")[1].split(":")[0])
    assert abs(reported - line) <= 1, msg
    assert not (tmp_path / "out.py").exists()
    with pytest.raises(dialect.DialectError, match="bad.xml:"):
        generate.render(bad)


def test_duplicate_message_id_rejected_by_mavgen(tmp_path):
    bad, line = _broken(tmp_path, '<message id="53001"', '<message id="53000"')
    with pytest.raises(dialect.DialectError) as exc:
        dialect.generate(bad, tmp_path / "out.py")
    assert "Duplicate message id 53000" in str(exc.value) and "bad.xml" in str(exc.value)
    assert "bad.xml:%d" % line in str(exc.value)


def test_generate_check_cli(tmp_path):
    assert generate.main(["--check"]) == 0
    stale = tmp_path / "messages.py"
    stale.write_text("MESSAGES = {}\n")
    assert generate.main(["--check", "--out", str(stale)]) == 1
    assert generate.main(["--out", str(stale)]) == 0 and generate.main(["--check", "--out", str(stale)]) == 0

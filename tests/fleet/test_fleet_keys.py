"""Signing keys: `tailbot keys new|show|provision`, and signed sessions (accepted with the key, not without)."""

from __future__ import annotations

import stat
import time

from fleet_fakecar import FakeCar, drive, free_port

from groundstation.cli import main
from groundstation.commands.keys import fingerprint
from groundstation.fleet.link import CarLink, read_key_file
from groundstation.fleet.records import RunRecorder, new_run_dir
from groundstation.fleet.tlog import summarize


def test_keys_new_show_never_print_the_key(tmp_path, capsys):
    kf = tmp_path / "cfg" / "signing.key"
    assert main(["keys", "new", "--key-file", str(kf)]) == 0
    key = read_key_file(kf)
    assert len(key) == 32 and stat.S_IMODE(kf.stat().st_mode) == 0o600
    out = capsys.readouterr().out
    assert fingerprint(key) in out and key.hex() not in out
    assert main(["keys", "show", "--key-file", str(kf)]) == 0
    out = capsys.readouterr().out
    assert fingerprint(key) in out and key.hex() not in out
    assert main(["keys", "new", "--key-file", str(kf)]) == 2            # never replaced silently
    assert "--force" in capsys.readouterr().err
    assert main(["keys", "new", "--key-file", str(kf), "--force"]) == 0
    assert read_key_file(kf) != key
    kf.chmod(0o644)
    assert main(["keys", "show", "--key-file", str(kf)]) == 2
    assert "chmod 600" in capsys.readouterr().err
    assert main(["keys", "provision", "--key-file", str(kf), "--port", "/dev/nonexistent-tty"]) == 2


def test_signed_session_talks_only_with_the_same_key(tmp_path):
    key = bytes(range(32))
    port = free_port()
    car = FakeCar(port, sysid=5, key=key)
    rec = RunRecorder(new_run_dir(tmp_path / "run"))
    link = CarLink.open("r1", f"tcp:127.0.0.1:{port}", sysid=5, key=key, recorder=rec)
    try:
        drive([car, link], lambda: link.session.health.heartbeats >= 2)
        op = link.session.fetch_params(3.0)
        drive([car, link], lambda: op.done, t0=3.0)
        assert op.ok
    finally:
        link.close()
        car.close()
        rec.close()
    s = summarize(tmp_path / "run" / "run.tlog")
    assert s["signed_frames"] == s["messages"] > 0                   # every frame, both directions
    port = free_port()
    car = FakeCar(port, sysid=5, key=key)
    link = CarLink.open("r1", f"tcp:127.0.0.1:{port}", sysid=5, key=bytes(32 * [7]))   # wrong key
    try:
        for i in range(300):
            car.poll(i * 0.01)
            link.poll(i * 0.01)
            time.sleep(0.0005)
        assert link.session.health.heartbeats == 0 and car.gcs_heartbeats == 0
    finally:
        link.close()
        car.close()


def test_provision_copies_the_key_with_mpremote(tmp_path, monkeypatch, capsys):
    kf = tmp_path / "signing.key"
    assert main(["keys", "new", "--key-file", str(kf)]) == 0
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    log = tmp_path / "mpremote.log"
    fake = bin_dir / "mpremote"          # records its arguments and the file it was asked to copy
    fake.write_text("#!/bin/sh\necho \"$@\" > %s\ncat \"$5\" >> %s\n" % (log, log))
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}:/usr/bin:/bin")
    port = tmp_path / "ttyACM0"
    port.write_text("")
    capsys.readouterr()
    assert main(["keys", "provision", "--key-file", str(kf), "--port", str(port)]) == 0
    args, content = log.read_text().splitlines()[:2]
    assert args.startswith(f"connect {port} fs cp ") and args.endswith(" :signing.key")
    assert bytes.fromhex(content) == read_key_file(kf)
    assert read_key_file(kf).hex() not in capsys.readouterr().out

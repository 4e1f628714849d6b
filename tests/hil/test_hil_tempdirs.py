"""hil.tempdirs: scratch folders of a killed harness are swept by the next one; live ones are kept."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from hil.tempdirs import OWNER_FILE, owned_tempdir, sweep_stale


def _age(d, seconds: float) -> None:
    t = time.time() - seconds
    os.utime(d, (t, t))


def test_a_dead_owners_folder_is_swept_and_live_ones_are_kept(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = tmp_path / "tailbot-hil-stale"
    stale.mkdir()
    (stale / OWNER_FILE).write_text(dead.stdout.strip())
    (stale / "r1").mkdir()
    _age(stale, 120)
    mine = owned_tempdir("tailbot-hil-", tmp_path)
    _age(mine, 120)
    young = tmp_path / "tailbot-hil-young"                    # owner not yet known to be gone: too young
    young.mkdir()
    (young / OWNER_FILE).write_text(dead.stdout.strip())
    foreign = tmp_path / "tailbot-hil-foreign"                # no owner file: not ours to delete
    foreign.mkdir()
    _age(foreign, 120)
    assert not stale.exists()                                 # owned_tempdir swept it
    assert (mine / OWNER_FILE).read_text() == str(os.getpid())
    assert sweep_stale("tailbot-hil-", tmp_path) == []
    assert mine.exists() and young.exists() and foreign.exists()

"""Scratch folders for simulated cars that do not outlive a killed harness.

A `kill -9` (or a CI timeout) skips every cleanup handler, so each harness-owned folder records its
owner's pid; the next harness to start removes folders whose owner is gone. Folders younger than
a minute are left alone: their owner may not have written its pid yet.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

OWNER_FILE = "owner.pid"
MIN_AGE_S = 60.0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:          # someone else's live process
        return True
    return True


def sweep_stale(prefix: str, root: str | Path | None = None, min_age_s: float = MIN_AGE_S) -> list[Path]:
    """Remove `<tmp>/<prefix>*` folders whose owner process has exited; returns what was removed."""
    base = Path(root or tempfile.gettempdir())
    removed: list[Path] = []
    now = time.time()
    for d in base.glob(prefix + "*"):
        try:
            if not d.is_dir() or now - d.stat().st_mtime < min_age_s:
                continue
            pid = int((d / OWNER_FILE).read_text().strip())
        except (OSError, ValueError):
            continue                 # not ours, unreadable, or owner not recorded: leave it
        if pid != os.getpid() and not _alive(pid):
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


def owned_tempdir(prefix: str, root: str | Path | None = None) -> Path:
    """A new scratch folder tagged with this process's pid (after sweeping stale ones)."""
    sweep_stale(prefix, root)
    d = Path(tempfile.mkdtemp(prefix=prefix, dir=str(root) if root else None))
    (d / OWNER_FILE).write_text(str(os.getpid()))
    return d

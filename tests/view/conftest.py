"""Browser fixtures: Debian's headless Chromium driven by selenium; screenshots are test artifacts.

The browser tests skip when Chromium is missing, except in CI (CI=true), where `.ci/run` installs
it and a missing browser is a failure.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = Path(os.environ.get("TAILBOT_ARTIFACTS", ROOT / "test-artifacts")) / "view"
URL_RE = re.compile(r"(http://[0-9.]+:\d+/(?:\?token=[\w-]+)?)")


def _chromium() -> tuple[str, str] | None:
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    return (browser, driver) if browser and driver else None


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    return ARTIFACTS


@pytest.fixture
def browser() -> Iterator:
    found = _chromium()
    if found is None:
        if os.environ.get("CI") == "true":
            pytest.fail("Chromium is required in CI: apt-get install -y chromium chromium-driver (.ci/run does)")
        pytest.skip("chromium / chromedriver not installed (apt-get install chromium chromium-driver)")
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,900"):
        opts.add_argument(a)
    opts.binary_location = found[0]
    drv = webdriver.Chrome(service=Service(found[1]), options=opts)
    drv.set_page_load_timeout(30)
    try:
        yield drv
    finally:
        drv.quit()


def wait_for(pred, timeout: float, what: str, proc: subprocess.Popen | None = None, every: float = 0.2):
    """Poll `pred()` until truthy; fail with `what` (and the process's stderr if it died)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"{what}: the process exited ({proc.returncode}) first")
        time.sleep(every)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


def read_url(stderr_path: Path, proc: subprocess.Popen, timeout: float = 90.0) -> str:
    """The URL a `tailbot ... --view` / `tailbot view` process printed on stderr."""
    def find() -> str | None:
        m = URL_RE.search(stderr_path.read_text() if stderr_path.exists() else "")
        return m.group(1) if m else None
    return wait_for(find, timeout, "the view URL on stderr", proc)


def spawn(args: list[str], tmp: Path, name: str) -> tuple[subprocess.Popen, Path]:
    err = tmp / f"{name}.stderr"
    out = tmp / f"{name}.stdout"
    proc = subprocess.Popen([sys.executable, "-m", "groundstation.cli", *args], cwd=ROOT,
                            stdout=out.open("w"), stderr=err.open("w"), text=True)
    return proc, err


def page_poses(drv) -> dict[str, dict]:
    """Every car's and object's drawn pose (from its SVG transform, arena units) and capture time."""
    return drv.execute_script("""
        const out = {};
        for (const g of document.querySelectorAll('#entities [data-id]')) {
          const m = /translate\\(([-\\d.e]+) ([-\\d.e]+)\\) rotate\\(([-\\d.e]+)\\)/.exec(g.getAttribute('transform'));
          out[g.dataset.id] = {x: +m[1], y: +m[2], deg: +m[3], captured: g.dataset.captured,
                               clock: document.getElementById('clock').dataset.t};
        }
        return out;""")


def _poses_count(run: Path) -> int:
    from groundstation.fleet.records import read_events

    return sum(1 for r in read_events(run / "events.jsonl") if r["kind"] == "poses")


@pytest.fixture(scope="session")
def killed_run(tmp_path_factory) -> Path:
    """The folder of a `tailbot sim` run killed with SIGKILL after ~6 s of pose records, with a torn
    last line appended (as a kill in the middle of a write leaves it); no summary.json."""
    tmp = tmp_path_factory.mktemp("killed")
    run = tmp / "run"
    sim, _ = spawn(["sim", "paper_fig3_9", "--no-camera", "--out", str(run)], tmp, "sim")
    try:
        wait_for(lambda: (run / "events.jsonl").exists() and _poses_count(run) > 60, 200, "6 s of pose records", sim)
        sim.send_signal(signal.SIGKILL)
        sim.wait(timeout=30)
    finally:
        if sim.poll() is None:
            sim.kill()
    assert not (run / "summary.json").exists()
    with (run / "events.jsonl").open("a") as f:
        f.write('{"t": 99.0, "kind": "poses", "entit')
    return run

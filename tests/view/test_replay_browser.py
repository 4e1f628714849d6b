"""`tailbot view RUN_DIR` on the folder of a run killed with SIGKILL (no summary, maybe a torn last
line): the replay slider shows the recorded poses, and play moves the time on."""

from __future__ import annotations

import json
import math
import signal
import time

import pytest

from tests.view.conftest import page_poses, read_url, spawn, wait_for


def _poses_records(run) -> list[dict]:
    from groundstation.fleet.records import read_events

    return [r for r in read_events(run / "events.jsonl") if r["kind"] == "poses"]


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_replay_of_a_killed_run(tmp_path, browser, artifacts, killed_run):
    run = killed_run
    records = _poses_records(run)

    view, err = spawn(["view", str(run), "--port", "0"], tmp_path, "view")
    try:
        url = read_url(err, view, timeout=60)
        assert "replaying" in err.read_text()
        browser.get(url)
        wait_for(lambda: browser.execute_script("return document.body.dataset.ready === '1'"), 30, "the page")
        assert browser.find_element("id", "access").text == "replay"
        assert not browser.find_element("id", "stop-all").is_enabled()
        n = int(browser.find_element("id", "slider").get_attribute("max")) + 1
        assert n == len(records)
        for i in (0, n // 3, n // 2, n - 1):
            browser.execute_script("const s = document.getElementById('slider'); s.value = arguments[0];"
                                   "s.dispatchEvent(new Event('input'));", i)
            drawn = page_poses(browser)
            rec = records[i]
            assert set(drawn) >= set(rec["entities"])
            for eid, (x, y, th) in rec["entities"].items():
                assert drawn[eid]["x"] == pytest.approx(x, abs=1e-4) and drawn[eid]["y"] == pytest.approx(y, abs=1e-4)
                assert drawn[eid]["deg"] == pytest.approx(math.degrees(th), abs=0.01)
                assert float(drawn[eid]["captured"]) == pytest.approx(rec["captured"][eid])
            assert float(browser.find_element("id", "clock").get_attribute("data-t")) == pytest.approx(rec["t"])
        assert "killed" in browser.find_element("id", "ended").text
        browser.save_screenshot(str(artifacts / "replay.png"))
        # play at 10x from the start: the time moves on
        browser.execute_script("const s = document.getElementById('slider'); s.value = 0;"
                               "s.dispatchEvent(new Event('input'));")
        browser.find_element("css selector", "#speed option[value='10']").click()
        browser.find_element("id", "play").click()
        time.sleep(1.5)
        assert float(browser.find_element("id", "clock").get_attribute("data-t")) > records[0]["t"] + 3.0
        assert json.loads(browser.execute_script("return JSON.stringify(view.replay.ended)"))["kind"] == "killed"
    finally:
        view.send_signal(signal.SIGINT)
        try:
            view.wait(timeout=20)
        finally:
            if view.poll() is None:
                view.kill()
    assert view.returncode == 0, err.read_text()[-500:]

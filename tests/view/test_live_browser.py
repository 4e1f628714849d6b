"""`tailbot sim --view` in a real browser (headless Chromium): the page shows the recorded poses,
a read-only page cannot stop anything, and STOP ALL ends the run with the firmware's ACK in the tlog."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import pytest

from tests.view.conftest import page_poses, read_url, spawn, wait_for


def _records(run: Path) -> list[dict]:
    return [r for r in (json.loads(line) for line in (run / "events.jsonl").read_text().splitlines())
            if r["kind"] == "poses"]


def _recorded_at(records: list[dict], entity: str, captured: float) -> tuple[float, float]:
    """The recorded position of `entity` for that capture time (interpolated between two records
    when the ≤ 10 Hz record rate skipped that frame)."""
    pts = [(r["captured"][entity], r["entities"][entity]) for r in records if entity in r["captured"]]
    for c, p in pts:
        if abs(c - captured) < 1e-6:
            return p[0], p[1]
    before = [(c, p) for c, p in pts if c < captured]
    after = [(c, p) for c, p in pts if c > captured]
    assert before and after, f"no record of {entity} around t = {captured}"
    (c0, p0), (c1, p1) = before[-1], after[0]
    a = (captured - c0) / (c1 - c0)
    return p0[0] + a * (p1[0] - p0[0]), p0[1] + a * (p1[1] - p0[1])


def _tlog_estop(run: Path) -> tuple[bool, bool]:
    from pymavlink import mavutil

    from protocol.dialect import ensure_dialect

    ensure_dialect()
    log = mavutil.mavlink_connection(str(run / "run.tlog"), dialect="tailbot")
    sent = acked = False
    while (m := log.recv_match()) is not None:
        if m.get_type() == "COMMAND_LONG" and m.command == 185:
            sent = True
        if m.get_type() == "COMMAND_ACK" and m.command == 185 and m.result == 0:
            acked = True
    return sent, acked


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_live_page_poses_readonly_and_stop(tmp_path, browser, artifacts):
    run = tmp_path / "run"
    video = tmp_path / "run.mp4"
    proc, err = spawn(["sim", "paper_fig3_9", "--out", str(run), "--view", "0", "--json", "--video", str(video)],
                      tmp_path, "sim")
    try:
        url = read_url(err, proc)
        assert "?token=" in url, "the terminal must print the page URL with its control token"
        readonly = url.split("?")[0]
        browser.get(url)
        wait_for(lambda: browser.execute_script(
            "return !!document.querySelector('#events li[data-kind=start]')"), 120, "a script to start", proc)
        # the scene is drawn to scale: the goal's circle has the scenario's radius (arena units)
        assert float(browser.find_element("css selector", "circle.goal").get_attribute("r")) == pytest.approx(0.30)
        assert browser.find_element("id", "access").text == "control"
        samples = []
        for _ in range(6):
            samples.append(page_poses(browser))
            time.sleep(0.7)
        chain = browser.find_element("css selector", "#chains polyline[data-id=r1]").get_attribute("points")
        assert len(chain.split()) >= 5, "the HIL's true chain links are drawn"
        assert len(browser.find_elements("css selector", "#plan li")) == 5, "the plan's primitive sequence is listed"
        # each step with its predicted collision probability (J3's share), the plan's sum above the list
        assert all("risk" in li.text for li in browser.find_elements("css selector", "#plan li"))
        assert "collision risk" in browser.find_element("css selector", "#plan .plan-costs").text
        assert "armed" in browser.find_element("css selector", "#cars tr[data-car=r1]").text
        browser.find_element("id", "frame-btn").click()         # the latest camera frame, on request
        wait_for(lambda: browser.execute_script(
            "const i = document.getElementById('frame'); return !i.hidden && i.complete && i.naturalWidth"),
            30, "the camera frame")
        browser.save_screenshot(str(artifacts / "live.png"))

        # a page opened without the token is read-only: its buttons are disabled, and a stop forced
        # through them (the page's own socket) is refused by the server; the run goes on
        control_tab = browser.current_window_handle
        browser.switch_to.new_window("tab")
        browser.get(readonly)
        wait_for(lambda: browser.find_element("id", "access").text == "read-only", 20, "the read-only badge")
        assert not browser.find_element("id", "stop-all").is_enabled()
        wait_for(lambda: browser.find_elements("css selector", "button.car-stop"), 20, "the per-car rows")
        assert all(not b.is_enabled() for b in browser.find_elements("css selector", "button.car-stop"))
        browser.execute_script("const b = document.getElementById('stop-all'); b.disabled = false; b.click();"
                               "view.ws.send(JSON.stringify({type: 'stop', car: 'r1'}));")
        wait_for(lambda: browser.execute_script(
            "return document.querySelectorAll('#events li[data-kind=refused]').length") >= 2, 20, "two refusals")
        browser.save_screenshot(str(artifacts / "readonly.png"))
        time.sleep(1.0)
        assert proc.poll() is None, "a read-only page stopped the run"
        kinds = [json.loads(line)["kind"] for line in (run / "events.jsonl").read_text().splitlines()]
        assert "interrupted" not in kinds and "stop_car" not in kinds and "emergency_stop" not in kinds
        browser.close()
        browser.switch_to.window(control_tab)

        # STOP ALL with the token: every car stopped through the runtime's stop path, ACK shown
        browser.find_element("id", "stop-all").click()
        ack = wait_for(lambda: browser.find_elements("id", "ack") and browser.find_element("id", "ack").text,
                       60, "the stop acknowledgement on the page", every=0.1)
        assert "r1: ACK" in ack
        browser.save_screenshot(str(artifacts / "stopped.png"))
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    stdout = (tmp_path / "sim.stdout").read_text()
    assert proc.returncode == 1, err.read_text()[-800:]
    doc = json.loads(stdout)
    assert doc["stopped_by"] == "operator" and doc["stop_acknowledged"] == {"r1": True}
    assert "live view" in doc["reason"]
    assert _tlog_estop(run) == (True, True)        # the emergency stop went out and the firmware ACKed it

    records = _records(run)
    import cv2

    frames = int(cv2.VideoCapture(str(video)).get(cv2.CAP_PROP_FRAME_COUNT))   # --video: 10 frames a second
    assert abs(frames - 10 * (records[-1]["t"] - records[0]["t"])) <= 2
    compared = 0
    for sample in samples:
        for eid, s in sample.items():
            if not s["captured"]:
                continue
            x, y = _recorded_at(records, eid, float(s["captured"]))
            d = math.hypot(s["x"] - x, s["y"] - y)
            assert d <= 0.02, f"{eid} drawn {d * 100:.1f} cm from its record at t = {s['captured']}"
            compared += 1
    assert compared >= 10, f"only {compared} drawn poses could be compared"

"""`--view` on the lab path: `tailbot run --view` against `tailbot sim serve --view`, in Chromium.

The run's page stops one car (per-car button: that car's emergency stop, ACKed) and then all
(the run ends, stopped by the operator); the serve's page shows the HIL's truth (chains) and its
STOP ALL ends the serve as SIGTERM does."""

from __future__ import annotations

import json
import selectors
import time

import pytest

from tests.lab.lab_helpers import Server, stop_acks
from tests.view.conftest import URL_RE, read_url, spawn, wait_for

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]


def _serve_url(srv: Server) -> str:
    sel = selectors.DefaultSelector()
    sel.register(srv.proc.stderr, selectors.EVENT_READ)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        if sel.select(timeout=0.5):
            m = URL_RE.search(srv.proc.stderr.readline())
            if m:
                return m.group(1)
    pytest.fail("sim serve --view printed no URL")


def test_run_and_serve_views(tmp_path, browser, artifacts, micropython):
    srv = Server("paper_fig3_9", "--view", "0")
    run = tmp_path / "run"
    proc = None
    try:
        serve_url = _serve_url(srv)
        proc, err = spawn(["run", "paper_fig3_9", *srv.link_args(), "--source", srv.ready["source"], "--no-sign",
                           "--out", str(run), "--json", "--view", "0"], tmp_path, "run")
        url = read_url(err, proc)
        browser.get(url)
        wait_for(lambda: browser.execute_script(
            "return !!document.querySelector('#events li[data-kind=start]')"), 240, "a script to start", proc)
        wait_for(lambda: browser.execute_script(
            "return document.querySelector('#entities [data-id=r1]').dataset.captured !== ''"), 30, "a tracked car")
        assert "tailbot run" not in browser.find_element("id", "exec-line").text
        browser.find_element("css selector", "button.car-stop[data-car=r1]").click()
        ack = wait_for(lambda: browser.find_elements("id", "ack") and browser.find_element("id", "ack").text,
                       60, "the per-car stop's acknowledgement", proc)
        assert "r1: ACK" in ack
        browser.save_screenshot(str(artifacts / "run-car-stopped.png"))
        if proc.poll() is None:
            browser.find_element("id", "stop-all").click()
        proc.wait(timeout=120)
        kinds = [json.loads(x)["kind"] for x in (run / "events.jsonl").read_text().splitlines()]
        assert "stop_car" in kinds and "scene" in kinds
        car_ack = [json.loads(x) for x in (run / "events.jsonl").read_text().splitlines()
                   if '"stop_acknowledged"' in x][0]
        assert car_ack["cars"] == {"r1": True}
        assert stop_acks(run / "run.tlog"), "the car's ACK of the emergency stop is in the tlog"

        browser.get(serve_url)
        wait_for(lambda: browser.find_elements("css selector", "#chains polyline[data-id=r1]"), 30, "the true chain")
        assert browser.find_element("id", "access").text == "control"
        browser.save_screenshot(str(artifacts / "serve.png"))
        browser.find_element("id", "stop-all").click()
        rc = srv.proc.wait(timeout=60)
        assert rc == 0
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
        src, serr = srv.stop()
    assert "stopped after" in serr

"""The heartbeat keeper: a busy control loop must not starve the cars' GCS failsafe (issue 30).

The loop below is "busy" for 1.5 s (no poll at all, as during a compile); with the keeper the
largest gap between GCS heartbeats in the tlog stays under 0.5 s on both links, without it the
gap is the whole busy time. Read back with `heartbeat_gaps`, the function `tailbot log` prints.
"""

from __future__ import annotations

import time

from fleet_fakecar import FakeCar, free_port

from groundstation.fleet.keeper import HeartbeatKeeper
from groundstation.fleet.link import CarLink
from groundstation.fleet.loop import Fleet
from groundstation.fleet.records import RunRecorder, new_run_dir
from groundstation.fleet.tlog import heartbeat_gaps, read_tlog


def _busy_run(tmp_path, keep: bool) -> tuple[dict, list[FakeCar], dict]:
    cars, links = [], {}
    for i in range(2):
        port = free_port()
        cars.append(FakeCar(port, sysid=i + 1))
        links[f"r{i + 1}"] = CarLink.open(f"r{i + 1}", f"tcp:127.0.0.1:{port}", sysid=i + 1)
    folder = new_run_dir(tmp_path / ("keep" if keep else "bare"))
    rec = RunRecorder(folder)
    for link in links.values():
        link.recorder = rec
    fleet = Fleet(links, rec)
    t0 = time.monotonic()

    def clock() -> float:
        return time.monotonic() - t0

    filled = {}
    try:
        if keep:
            fleet.keep_heartbeats(clock)

        def cycle_for(seconds: float) -> None:
            end = clock() + seconds
            while clock() < end:
                now = clock()
                for c in cars:
                    c.poll(now)
                fleet.poll(now)
                time.sleep(0.01)

        cycle_for(1.0)
        time.sleep(1.5)                           # the loop is busy (a compile): nobody polls
        cycle_for(0.5)
        if fleet.keeper is not None:
            filled = dict(fleet.keeper.filled)
    finally:
        fleet.close()
        rec.close()
        for c in cars:
            c.close()
    return heartbeat_gaps(read_tlog(folder / "run.tlog")), cars, filled


def test_keeper_fills_the_gap_of_a_busy_loop_on_every_link(tmp_path):
    gaps, cars, filled = _busy_run(tmp_path, keep=True)
    assert set(gaps) == {"0", "1"}, gaps                          # the two links apart in one tlog
    assert all(g["max_gap_s"] <= 0.5 for g in gaps.values()), gaps
    assert all(n >= 3 for n in filled.values()), filled           # the keeper, not the loop, sent them
    assert all(c.gcs_heartbeats >= 8 for c in cars)               # and they reached the cars


def test_without_the_keeper_the_busy_loop_shows_as_the_gap(tmp_path):
    gaps, _, _ = _busy_run(tmp_path, keep=False)
    assert all(g["max_gap_s"] >= 1.4 for g in gaps.values()), gaps


def test_keeper_tick_sends_only_after_max_gap():
    class Link:
        def __init__(self) -> None:
            self.last_heartbeat: float | None = None
            self.sent: list[float] = []

        def send_heartbeat(self, now: float) -> None:
            self.sent.append(now)
            self.last_heartbeat = now

    a, b = Link(), Link()
    b.last_heartbeat = 0.0
    k = HeartbeatKeeper({"a": a, "b": b}, lambda: 0.0, max_gap=0.3)
    k.tick(0.2)
    k.tick(0.31)
    k.tick(0.5)
    assert a.sent == [] and b.sent == [0.31]                      # a has not started: the session sends first
    assert k.filled == {"a": 0, "b": 1}

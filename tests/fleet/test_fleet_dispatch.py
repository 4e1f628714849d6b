"""Dispatch and monitoring against fake cars: queues, groups, stall/fault detection, stop-all."""

from __future__ import annotations

from fleet_fakecar import FakeCar, drive, free_port

from groundstation.fleet.dispatch import FAILED, FINISHED, STOPPED, Dispatcher, ScriptIds
from groundstation.fleet.link import CarLink
from groundstation.fleet.monitor import MonitorConfig, ScriptWatch
from groundstation.fleet.session import CarSession
from groundstation.mocct import docking as D
from groundstation.mocct import recipes as R


def fleet(n: int, **kw):
    cars, links = [], {}
    for i in range(n):
        port = free_port()
        cars.append(FakeCar(port, sysid=i + 1, **kw))
        links[f"r{i + 1}"] = CarLink.open(f"r{i + 1}", f"tcp:127.0.0.1:{port}", sysid=i + 1)
    return cars, links


def close(cars, links):
    for link in links.values():
        link.close()
    for c in cars:
        c.close()


def test_queue_group_and_completion():
    cars, links = fleet(2)
    events = []
    d = Dispatcher({k: v.session for k, v in links.items()}, on_event=events.append)
    ids = ScriptIds(1000)
    try:
        a = R.transit((0.0, 0.0, 0.0), (1.0, 0.0), ids())
        b = R.transit((1.0, 0.0, 0.0), (1.0, 1.0), ids())
        j1 = d.dispatch("r1", a.script, label="transit")
        j2 = d.dispatch("r1", b.script, label="transit")
        dk = D.dock((0, 0, 0), (1, 1, 0), ids=(ids(), ids()))
        group = d.dispatch_group({"r2": dk["anchor"].script, "r1": dk["follower"].script}, "dock1")
        parts = cars + list(links.values()) + [d]
        drive(parts, d.idle, limit=30)
        assert [j.state for j in (j1, j2, *group)] == [FINISHED] * 4
        assert j2.started_at >= j1.finished_at                     # one script at a time per car
        g1, g2 = group
        assert g1.started_at == g2.started_at                       # the pair starts together
        assert cars[0].runs == {j1.script.script_id: 1, j2.script.script_id: 1, g2.script.script_id: 1}
        kinds = [e.kind for e in events]
        assert kinds.count("dispatch") == 4 and kinds.count("script_done") == 4
    finally:
        close(cars, links)


def test_same_script_dispatched_twice_runs_once():
    cars, links = fleet(1)
    d = Dispatcher({"r1": links["r1"].session})
    try:
        sc = R.transit((0.0, 0.0, 0.0), (0.5, 0.0), 77).script
        j1, j2 = d.dispatch("r1", sc), d.dispatch("r1", sc)
        drive(cars + list(links.values()) + [d], d.idle)
        assert j1.state == j2.state == FINISHED
        assert cars[0].runs == {77: 1} and cars[0].received["MISSION_COUNT"] == 1
    finally:
        close(cars, links)


def test_stop_all_reaches_every_car_first():
    cars, links = fleet(2, seg_time=50.0)                        # scripts that would run for minutes
    d = Dispatcher({k: v.session for k, v in links.items()})
    try:
        for i, car in enumerate(("r1", "r2")):
            d.dispatch(car, R.transit((0, 0, 0), (1.0, 0.5 * i), 500 + i).script)
        parts = cars + list(links.values()) + [d]
        t = drive(parts, lambda: all(c.running for c in cars))
        ops = d.stop_all(t, "operator interrupt")
        drive(parts, lambda: all(o.done for o in ops), t0=t)
        assert all(o.ok for o in ops) and all(c.estopped and not c.running for c in cars)
        assert all(j.state == STOPPED for j in d.history)
    finally:
        close(cars, links)


def test_stall_fault_and_tracking_loss_verdicts():
    s = CarSession("r1", (1, 1))
    w = ScriptWatch(9, 0.0, MonitorConfig(stall_after=2.0, tracking_lost_after=0.5))
    status = {"script_id": 9, "progress": 0.1, "distance": 0.05, "segment": 0, "n_segments": 2, "state": 2,
              "reason": 0}
    s.receive(0.1, "TAILBOT_SCRIPT_STATUS", 1, 1, status)
    assert w.check(0.2, s, 0.1).state == "running"
    assert w.check(1.0, s, 0.9).state == "tracking_lost"
    assert w.check(2.5, s, 0.1).state == "stalled"                 # progress unchanged since 0.2 s
    s.receive(2.6, "TAILBOT_SCRIPT_STATUS", 1, 1, dict(status, progress=0.5))
    assert w.check(2.7, s, 0.1).state == "running"
    s.receive(2.8, "TAILBOT_FAULT", 1, 1, {"time_boot_ms": 5, "code": 7, "detail": 3})
    v = w.check(2.9, s, 0.1)
    assert v.state == "failed" and "fault code 7" in v.reason
    assert w.check(3.0, s, 0.1) == v                                # final verdicts stick


def test_group_member_failure_aborts_partner():
    cars, links = fleet(2)
    cars[1].drop_in = {"MISSION_COUNT": 1.0}                     # r2 never takes its script
    d = Dispatcher({k: v.session for k, v in links.items()})
    try:
        dk = D.dock((0, 0, 0), (1, 1, 0), ids=(41, 42))
        g = d.dispatch_group({"r1": dk["anchor"].script, "r2": dk["follower"].script}, "dock")
        drive(cars + list(links.values()) + [d], d.idle, limit=40)
        assert [j.state for j in g] == [FAILED, FAILED]
        assert cars[0].runs == {} and "partner r2 failed" in g[0].reason
    finally:
        close(cars, links)


def test_lost_car_pauses_its_queue_until_the_link_is_back():
    cars, links = fleet(1)
    d = Dispatcher({"r1": links["r1"].session})
    parts = cars + list(links.values()) + [d]
    try:
        t = drive(parts, lambda: links["r1"].session.connected)
        cars[0].silent = True
        t = drive(parts, lambda: links["r1"].session.lost, t0=t)
        job = d.dispatch("r1", R.transit((0, 0, 0), (0.6, 0.0), 88).script)
        for i in range(100):
            for p in parts:
                p.poll(t + i * 0.01)
        assert job.state == "queued" and "MISSION_COUNT" not in cars[0].received
        cars[0].silent = False
        drive(parts, d.idle, t0=t + 1.0)
        assert job.state == FINISHED and cars[0].runs == {88: 1}
    finally:
        close(cars, links)


def test_fleet_loop_feeds_poses_logs_and_detects_tracking_loss(tmp_path):
    from groundstation.fleet.loop import Fleet
    from groundstation.fleet.records import RunRecorder, new_run_dir, read_events

    cars, links = fleet(2, seg_time=50.0)
    folder = new_run_dir(tmp_path / "run")
    rec = RunRecorder(folder)
    f = Fleet(links, rec, MonitorConfig(tracking_lost_after=0.5), pose_log_hz=10.0)
    f.assign("r1", target="o1", partner="r2")
    try:
        f.dispatcher.dispatch("r1", R.transit((0, 0, 0), (1.0, 0.0), 61).script)
        t = 0.0
        while not cars[0].running:
            f.feed_poses(t, {"r1": (0.1 * t, 0.0, 0.0), "r2": (1.0, 1.0, 0.0), "o1": (0.5, 0.5, 0.0)})
            for p in cars + [f]:
                p.poll(t)
            t += 0.01
            assert t < 10
        seen = {p.entity for p in cars[0].poses}
        assert seen == {0, 1, 2}                                   # own, target object, partner
        while f.dispatcher.history[0].state != FAILED:               # the camera stops seeing o1
            f.feed_poses(t, {"r1": (0.1 * t, 0.0, 0.0)})
            for p in cars + [f]:
                p.poll(t)
            t += 0.01
            assert t < 20
        assert "tracking_lost" in f.dispatcher.history[0].reason
        drive(cars + [f], lambda: cars[0].state == 5, t0=t)            # the dispatcher aborted the script
        assert cars[0].running is None
        f.interrupt(t)
        drive(cars + [f], lambda: all(c.estopped for c in cars), t0=t)
    finally:
        rec.close()
        close(cars, links)
    kinds = [e["kind"] for e in read_events(folder / "events.jsonl")]
    assert {"poses", "dispatch", "start", "script_failed", "stop_all", "emergency_stop"} <= set(kinds)


def test_a_redispatched_group_never_meets_the_ghosts_of_its_first_attempt():
    """Issue 30's deadlock: a step's first transit fails, the executive drops the step's unstarted group
    (state "stopped") and re-dispatches the step, whose group has the same name. The new attempt must
    start: a group is one dispatch, not a name."""
    cars, links = fleet(2)
    cars[0].drop_first = {"MISSION_COUNT": 50}                  # r1's first upload never gets through
    d = Dispatcher({k: v.session for k, v in links.items()})
    ids = ScriptIds(3000)
    parts = cars + list(links.values()) + [d]
    name = "s1:r1+r2:o3->o3"
    try:
        transit = d.dispatch("r1", R.transit((0.0, 0.0, 0.0), (1.0, 0.0), ids()).script, label="transit")
        dk = D.dock((0, 0, 0), (1, 1, 0), ids=(ids(), ids()))
        first = d.dispatch_group({"r2": dk["anchor"].script, "r1": dk["follower"].script}, name, label="dock")
        t = drive(parts, lambda: transit.state == FAILED, limit=40)
        for j in first:                                         # what MultiObjectExecutive._watch does
            if j.start is None:
                j.state, j.reason = STOPPED, "an earlier job of the step failed"
        t = drive(parts, d.idle, t0=t)
        cars[0].drop_first = {}
        again = d.dispatch("r1", R.transit((0.0, 0.0, 0.0), (1.0, 0.0), ids()).script, label="transit")
        dk2 = D.dock((0, 0, 0), (1, 1, 0), ids=(ids(), ids()))
        second = d.dispatch_group({"r2": dk2["anchor"].script, "r1": dk2["follower"].script}, name, label="dock")
        drive(parts, d.idle, t0=t, limit=30)
        assert again.state == FINISHED and [j.state for j in second] == [FINISHED, FINISHED]
        assert second[0].started_at == second[1].started_at
        assert first[0].group != second[0].group and first[0].group_name == second[0].group_name == name
    finally:
        close(cars, links)


def test_a_group_whose_part_ended_unstarted_fails_at_once():
    """The partner's part was dropped before it started: the waiting member must not wait for it."""
    cars, links = fleet(2)
    events = []
    d = Dispatcher({k: v.session for k, v in links.items()}, on_event=events.append)
    parts = cars + list(links.values()) + [d]
    try:
        dk = D.dock((0, 0, 0), (1, 1, 0), ids=(51, 52))
        block = d.dispatch("r1", R.transit((0.0, 0.0, 0.0), (1.0, 0.0), 50).script)
        g = d.dispatch_group({"r2": dk["anchor"].script, "r1": dk["follower"].script}, "dock", label="dock")
        t = drive(parts, lambda: g[0].state == "ready")
        g[1].state, g[1].reason = STOPPED, "an earlier job of the step failed"
        drive(parts, d.idle, t0=t)
        assert block.state == FINISHED and g[0].state == FAILED and g[0].start is None
        assert "r1's part ended (stopped" in g[0].reason and 52 not in cars[0].runs and cars[1].runs == {}
    finally:
        close(cars, links)


def test_a_group_member_waits_for_its_partner_only_until_the_deadline():
    cars, links = fleet(2, seg_time=50.0)                       # r1's first script runs for minutes
    events = []
    d = Dispatcher({k: v.session for k, v in links.items()}, MonitorConfig(group_start_slack=1.0),
                   on_event=events.append)
    parts = cars + list(links.values()) + [d]
    try:
        block = d.dispatch("r1", R.transit((0.0, 0.0, 0.0), (0.5, 0.0), 60).script)
        budget = sum(s.timeout for s in block.script.segments) + 1.0
        dk = D.dock((0, 0, 0), (1, 1, 0), ids=(61, 62))
        g = d.dispatch_group({"r2": dk["anchor"].script, "r1": dk["follower"].script}, "dock", label="dock")
        drive(parts, lambda: g[0].state == FAILED, limit=budget + 10)
        wait = next(e for e in events if e.kind == "wait")
        assert wait.car == "r2" and wait.data["what"] == "partners" and wait.data["partners"] == ["r1"]
        assert abs(wait.data["within_s"] - budget) < 0.2
        assert "not ready by the wait's deadline" in g[0].reason and g[0].finished_at - wait.t >= budget - 0.05
        assert g[1].state == FAILED and "partner r2 failed" in g[1].reason and cars[1].runs == {}
    finally:
        close(cars, links)


def test_a_script_starts_only_on_a_fresh_pose_of_its_car():
    cars, links = fleet(1)
    events = []
    age = {"r1": 2.0}
    d = Dispatcher({"r1": links["r1"].session}, MonitorConfig(start_pose_wait=1.5),
                   pose_age=lambda car, now: age[car], on_event=events.append)
    parts = cars + list(links.values()) + [d]
    try:
        stale = d.dispatch("r1", R.transit((0, 0, 0), (0.5, 0.0), 71).script)
        t = drive(parts, lambda: stale.state == FAILED)
        assert stale.reason.startswith("tracking_lost: no pose of r1") and cars[0].runs == {}
        waits = [e for e in events if e.kind == "wait"]
        assert len(waits) == 1 and waits[0].data["what"] == "fresh pose"
        assert 1.5 <= stale.finished_at - waits[0].t <= 1.6
        age["r1"] = 0.1                                          # tracked again: the next one starts
        fresh = d.dispatch("r1", R.transit((0, 0, 0), (0.5, 0.0), 72).script)
        drive(parts, d.idle, t0=t)
        assert fresh.state == FINISHED and cars[0].runs == {72: 1}
    finally:
        close(cars, links)

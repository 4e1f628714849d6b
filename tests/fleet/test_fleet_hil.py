"""The fleet layer inside the HIL orchestrator: pty radio link, simulated clock, real firmware."""

from __future__ import annotations

import math

from groundstation.fleet.dispatch import FINISHED
from groundstation.fleet.link import CarLink
from groundstation.fleet.loop import Fleet
from groundstation.fleet.records import RunRecorder, new_run_dir
from groundstation.fleet.tlog import summarize
from groundstation.mocct import recipes as R
from hil.orchestrator import Orchestrator


def test_transit_through_the_orchestrator_on_sim_time(tmp_path):
    folder = new_run_dir(tmp_path / "run")
    with Orchestrator(None, camera=False) as orch, RunRecorder(folder) as rec:
        rid = orch.scenario.robots[0].id
        link = CarLink.open(rid, orch.pty_path(rid), sysid=orch.sysid(rid), recorder=rec)
        fleet = Fleet({rid: link}, rec)

        def ground_station(t: float) -> None:          # called in lockstep every 10 ms of sim time
            fleet.feed_poses(t, {rid: orch.world.poses()[rid]})
            fleet.poll(t)

        orch.every(0.01, ground_station)
        orch.step_until(2.0)
        s = link.session
        assert s.health.heartbeats >= 1 and s.connected
        arm = s.arm(orch.clock.now())
        orch.step_until(2.5)
        assert arm.ok, arm.error
        pose = orch.world.poses()[rid]
        goal = (pose[0] + 0.6, pose[1] + 0.3)
        job = fleet.dispatcher.dispatch(rid, R.transit(pose, goal, 77).script)
        t = 2.5
        while not fleet.dispatcher.idle() and t < 20:
            t += 0.25
            orch.step_until(t)
        assert job.state == FINISHED, (job.state, job.reason, s.progress)
        end = orch.world.poses()[rid]
        assert math.dist(end[:2], goal) < 0.15
        link.close()
    s = summarize(folder / "run.tlog")
    assert s["scripts"]["77"]["state"] == "done" and s["uploads"][0]["result"] == "accepted"
    assert 3.0 < s["duration_s"] < 25.0                 # tlog time is simulated time

"""End-to-end HIL: the default single-object scenario, and a motion script through the whole loop.

Whole loop = ground station (pymavlink over the pty) -> simulated radio -> firmware under
MicroPython -> physics -> virtual camera -> AprilTag tracking -> back to the ground station.
The 10-seed sweep is `bench/sim.py` (too long for CI).
"""

from __future__ import annotations

import math

import pytest

from groundstation.scenario import load_scenario
from hil.simrun import SimOptions, run_scenario
from protocol import script as S


def _check_run(res: dict, sc) -> None:
    goal = sc.goal(sc.task.goal)
    err = res["goal_errors"][sc.task.object]
    assert res["success"], (res["reason"], res["goal_errors"], res["primitives"])
    assert err <= goal.radius
    assert res["failures"] == 0
    # the run's tlog opens with pymavlink and holds the uploads, their acks and the progress reports
    from pathlib import Path

    from pymavlink import mavutil

    from protocol.dialect import ensure_dialect

    ensure_dialect()
    log = mavutil.mavlink_connection(str(Path(res["out_dir"]) / "run.tlog"), dialect="tailbot")
    names = set()
    while (m := log.recv_match()) is not None:
        names.add(m.get_type())
    assert {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK", "COMMAND_LONG", "COMMAND_ACK",
            "TAILBOT_SCRIPT_STATUS", "HEARTBEAT"} <= names, names
    # the whole-run figures the CLI reports
    assert res["sim_time_s"] > 0 and res["wall_time_s"] > 0
    assert res["real_time_factor"] == pytest.approx(res["sim_time_s"] / res["wall_time_s"], rel=1e-2)


def test_default_scenario_reaches_goal_with_camera_tracking(tmp_path):
    """Seed 1 with the real tracking path (camera frames -> Tracker) and the MicroPython firmware."""
    sc = load_scenario("paper_fig3_9")
    res = run_scenario(sc, SimOptions(seed=1, out=str(tmp_path / "cam"), max_time=300.0, progress=False))
    _check_run(res, sc)
    assert res["primitives_executed"] <= 20


@pytest.mark.parametrize("seed", [2, 3])
def test_default_scenario_reaches_goal_other_seeds_physics_poses(tmp_path, seed):
    """Other seeds on physics truth poses (fast): planning, compile, firmware and physics still close the loop."""
    sc = load_scenario("paper_fig3_9")
    res = run_scenario(sc, SimOptions(seed=seed, out=str(tmp_path / f"s{seed}"), camera=False, max_time=300.0,
                                      progress=False))
    _check_run(res, sc)


def test_motion_script_runs_through_whole_loop_and_tracking_matches_physics():
    """A LINE + ARC + LINE script dispatched over the pty; the tracked end pose is the physics pose (1 cm)."""
    from groundstation.fleet.link import CarLink
    from groundstation.fleet.loop import Fleet
    from groundstation.tracking import Tracker
    from hil.inproc import loop_pose_lag, provision_firmware_params
    from hil.orchestrator import Orchestrator

    sc = load_scenario("paper_fig3_9")
    with Orchestrator(sc, seed=5, camera=True, camera_hz=15.0) as orch:
        provision_firmware_params(orch, loop_pose_lag(orch, 0.02))
        orch.start()
        tracker = Tracker(sc, orch._camera.intrinsics)
        latest: list = []
        orch.on_frame(lambda frame, t: latest.append(tracker.update(frame, t)))
        link = CarLink.open("r1", orch.pty_path("r1"), sysid=orch.sysid("r1"))
        fleet = Fleet({"r1": link})
        session = link.session
        x0, y0, _ = sc.robots[0].pose
        script = S.Script(7, [
            S.Segment(S.LINE, 0.4, 0, 10.0, 0.0, x0 + 0.5, y0),
            S.Segment(S.ARC, 0.4, 0, 10.0, -math.pi / 2, x0 + 0.5, y0 - 0.35),
            S.Segment(S.LINE, 0.4, 0, 10.0, 0.0, x0 + 0.85, y0 - 0.75),
        ])
        arm, job, t_end = None, None, 40.0
        while orch.clock.now() < t_end:
            orch.step_until(orch.clock.now() + 0.02)
            now = orch.clock.now()
            if not latest:
                continue
            st = latest[-1]
            fleet.feed_poses(now, st.poses(), {k: e.stopped for k, e in st.entities.items()})
            fleet.poll(now)
            if arm is None:
                arm = session.arm(now)
            elif job is None and arm.done:
                assert arm.ok, arm.error
                job = fleet.dispatcher.dispatch("r1", script, label="e2e")
            elif job is not None and job.state in ("finished", "failed", "stopped"):
                break
        assert job is not None and job.state == "finished", (job and job.state, job and getattr(job, "reason", ""))
        orch.run_for(1.0)                                  # car at rest, a few fresh frames
        truth = orch.world.poses()["r1"]
        tracked = latest[-1].entities["r1"]
        link.close()
    # the car drove the script: it ends near the last LINE's end point ...
    assert math.hypot(truth[0] - (x0 + 0.85), truth[1] - (y0 - 0.75)) < 0.08, truth
    # ... and the camera -> tracking path reports where physics put it
    assert tracked.visible and tracked.stopped
    assert math.hypot(tracked.pose[0] - truth[0], tracked.pose[1] - truth[1]) < 0.01, (tracked.pose, truth)
    assert abs(math.remainder(tracked.pose[2] - truth[2], 2 * math.pi)) < 0.05

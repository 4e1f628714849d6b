"""Plan a scenario's task and build the executive that runs it (shared by `tailbot sim` and `tailbot run`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from groundstation.executive import EventSink, ExecConfig, SingleObjectExecutive
from groundstation.fleet.loop import Fleet
from groundstation.geometry import Pose
from groundstation.scenario import Scenario

ExecutiveFactory = Callable[[Fleet, Mapping[str, int], EventSink], Any]


def prepare(sc: Scenario, seed: int, *, model: str | None = None, nodes: int | None = None,
            algo: str | None = None, clear_estop: bool = False) -> tuple[Any, ExecutiveFactory]:
    """The plan of the scenario's task and a factory `make(fleet, sysids, event) -> executive`.

    `clear_estop`: the executive force-arms, clearing a latched emergency stop (an operator's action)."""
    if sc.task.kind == "single":
        from groundstation.planning.planner import Planner

        # replanning reuses the tree (Planner.reuse_radius); allow one replan per primitive of the executive
        planner = Planner(sc, seed=seed, model=model, nodes=nodes, max_replans=ExecConfig().max_primitives)
        plan = planner.plan()

        def make(fleet: Fleet, sysids: Mapping[str, int], event: EventSink) -> SingleObjectExecutive:
            return SingleObjectExecutive(sc, fleet, planner, config=ExecConfig(clear_estop=clear_estop), event=event)

        return plan, make
    from groundstation.executive_multi import MultiConfig, MultiObjectExecutive
    from groundstation.mocct.plan import plan_for_execution
    from groundstation.scenario_check import check_hook_tails

    check_hook_tails(sc)          # a single hook the tails cannot make would only time out on the floor

    mplan = plan_for_execution(sc, algo)    # A* for small instances, ONS beyond (mocct.plan.execution_algo)

    def make_multi(fleet: Fleet, sysids: Mapping[str, int], event: EventSink) -> MultiObjectExecutive:
        return MultiObjectExecutive(sc, fleet, mplan, sysids, event=event,
                                    config=MultiConfig(clear_estop=clear_estop))

    return mplan, make_multi


def goal_errors(sc: Scenario, poses: Mapping[str, Pose]) -> dict[str, float]:
    """Single task: the object's distance to its goal. Multi: each object's distance to the nearest goal."""
    if sc.task.kind == "single":
        g = sc.goal(sc.task.goal)
        p = poses.get(sc.task.object)
        return {sc.task.object: round(math.hypot(p[0] - g.position[0], p[1] - g.position[1]), 4) if p else None}
    out = {}
    for o in sc.objects:
        p = poses.get(o.id)
        out[o.id] = None if p is None else round(
            min(math.hypot(p[0] - g.position[0], p[1] - g.position[1]) for g in sc.goals), 4)
    return out


def plan_summary(sc: Scenario, plan: Any) -> dict[str, Any]:
    if sc.task.kind == "single":
        return {"primitives": [s.name for s in plan.steps], "costs": plan.to_json()["costs"],
                "planning_time_s": plan.planning_time_s}
    return {"cost": plan.cost, "steps": len(plan.steps), "planning_time_s": plan.planning_time_s,
            "algo": getattr(plan, "algo", None)}


def task_success(sc: Scenario, out: Any, poses: Mapping[str, Pose]) -> tuple[bool, dict[str, Any]]:
    """Whether the run met the task on the given (final) poses, plus extra result fields."""
    if sc.task.kind == "single":
        err = goal_errors(sc, poses)[sc.task.object]
        return bool(out.success and err is not None and err <= sc.goal(sc.task.goal).radius), {}
    from groundstation.executive_multi import formula_holds

    sat = formula_holds(sc, poses)
    return bool(out.success and sat), {"satisfied": sat}


def with_planner(sc: Scenario, *, variant: str | None = None, primitives: tuple[str, ...] | None = None,
                 preferences: Mapping[str, float] | None = None) -> Scenario:
    """The scenario with its planner's variant, primitive set or preferences α overridden
    (`tailbot sim|plan single --variant/--preferences`, study cells); unset ones keep the file's."""
    from dataclasses import replace

    pl = sc.planner
    if variant is not None:
        pl = replace(pl, variant=variant)
    if primitives is not None:
        pl = replace(pl, primitives=tuple(primitives))
    if preferences:
        from groundstation.scenario import complete_preferences

        # the whole vector is replaced: two given values fix the third (§3.5.2.3)
        pl = replace(pl, preferences=complete_preferences(dict(preferences), "--preferences"))
    return replace(sc, planner=pl)


def parse_preferences(text: str) -> dict[str, float]:
    """`time=0.0003,safety=0.1` -> dict of two or three values, every one finite and >= 0, that
    `complete_preferences` accepts (the third is 1 − the others; three must sum to 1); BadInput otherwise."""
    from groundstation.errors import BadInput

    out: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        k, sep, v = part.partition("=")
        k = k.strip()
        if not sep or k not in ("time", "accuracy", "safety"):
            raise BadInput(f"--preferences {text!r}: expected two of time=A,accuracy=B,safety=C")
        try:
            val = float(v)
        except ValueError:
            raise BadInput(f"--preferences: {k}={v!r} is not a number") from None
        if not math.isfinite(val) or val < 0:
            raise BadInput(f"--preferences: {k} must be a finite number >= 0, got {v.strip()}")
        out[k] = val
    from groundstation.scenario import complete_preferences

    complete_preferences(out, "--preferences")
    return out

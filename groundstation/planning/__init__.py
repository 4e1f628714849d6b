"""Single-object planning (Kim 2017, ch. 3): primitive models, Dubins paths, particle RRT, search.

Public API (see README.md in this folder): `plan_single`, `Planner`, `SinglePlan`, `PlanStep`,
`Weights`, `load_model`.
"""

from groundstation.planning.models import Model, Primitive, load_model
from groundstation.planning.motion import MotionSegment, RobotMotion
from groundstation.planning.planner import PlanCosts, Planner, PlanStep, SinglePlan, plan_single
from groundstation.planning.search import TIME_SCALE, GoalRegion, Weights

__all__ = ["Model", "Primitive", "load_model", "MotionSegment", "RobotMotion", "PlanCosts", "Planner", "PlanStep",
           "SinglePlan", "plan_single", "GoalRegion", "Weights", "TIME_SCALE"]

"""MOCCT: multi-object collection via cooperative towing (Kim 2017, chapter 4).

Public API: `plan_multi(scenario, algo, mode, time_limit) -> MultiPlan` (see README.md here).
"""

from groundstation.mocct.model import Options
from groundstation.mocct.plan import ALGOS, Action, MultiPlan, plan_multi
from groundstation.mocct.search import SearchLimit

__all__ = ["ALGOS", "Action", "MultiPlan", "Options", "SearchLimit", "plan_multi"]

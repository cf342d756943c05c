"""Planning: objectives score candidate cells; planners choose the team's moves."""

from aslap.planning.objectives import EpistemicVariance, Objective, TotalVariance
from aslap.planning.planners import MyopicPlanner, Planner
from aslap.planning.registry import OBJECTIVES, PLANNERS, make_objective, make_planner

__all__ = [
    "OBJECTIVES",
    "PLANNERS",
    "EpistemicVariance",
    "MyopicPlanner",
    "Objective",
    "Planner",
    "TotalVariance",
    "make_objective",
    "make_planner",
]

"""Planning: objectives score candidate cells; planners choose the team's moves."""

from aslap.planning.objectives import OBJECTIVES, EpistemicVariance, Objective, TotalVariance
from aslap.planning.planners import MyopicPlanner, Planner

__all__ = [
    "OBJECTIVES",
    "EpistemicVariance",
    "MyopicPlanner",
    "Objective",
    "Planner",
    "TotalVariance",
]

"""The classes behind the planner and objective names of :mod:`aslap.config` (which
holds the names and each planner's options, so that configuration does not import the
planners)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from aslap.errors import InputError
from aslap.planning.infogain import InfoGainPlanner
from aslap.planning.lookahead import LookaheadPlanner
from aslap.planning.objectives import EpistemicVariance, Objective, TotalVariance
from aslap.planning.planners import MyopicPlanner, Planner

if TYPE_CHECKING:
    from aslap.config import MissionConfig

PLANNERS: dict[str, type] = {
    "paper": MyopicPlanner,
    "info-gain": InfoGainPlanner,
    "lookahead": LookaheadPlanner,
}

OBJECTIVES: dict[str, type] = {"total": TotalVariance, "epistemic": EpistemicVariance}


def _lookup(table: dict[str, type], kind: str, name: str) -> type:
    try:
        return table[name]
    except KeyError:
        raise InputError(f"unknown {kind} {name!r}; valid: {', '.join(table)}") from None


def planner_class(name: str) -> type:
    """The planner registered as ``name`` (an InputError listing the valid names)."""
    return _lookup(PLANNERS, "planner", name)


def make_objective(name: str) -> Objective:
    return _lookup(OBJECTIVES, "objective", name)()


def make_planner(config: MissionConfig) -> Planner:
    """The planner a mission configuration names, with its options."""
    return planner_class(config.planner).from_config(config)

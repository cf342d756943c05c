"""The classes behind the planner and objective names of :mod:`aslap.config` (which
holds the names and each planner's options, so that configuration does not import the
planners)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from aslap.errors import InputError
from aslap.planning.infogain import InfoGainPlanner
from aslap.planning.lookahead import LookaheadPlanner
from aslap.planning.objectives import OBJECTIVES, make_objective
from aslap.planning.planners import MyopicPlanner, Planner

if TYPE_CHECKING:
    from aslap.config import MissionConfig

__all__ = ["OBJECTIVES", "PLANNERS", "make_objective", "make_planner", "planner_class"]

PLANNERS: dict[str, type] = {
    "paper": MyopicPlanner,
    "info-gain": InfoGainPlanner,
    "lookahead": LookaheadPlanner,
}


def _lookup(table: dict[str, type], kind: str, name: str) -> type:
    try:
        return table[name]
    except KeyError:
        raise InputError(f"unknown {kind} {name!r}; valid: {', '.join(table)}") from None


def planner_class(name: str) -> type:
    """The planner registered as ``name`` (an InputError listing the valid names)."""
    return _lookup(PLANNERS, "planner", name)


def make_planner(config: MissionConfig) -> Planner:
    """The planner a mission configuration names, with its options."""
    return planner_class(config.planner).from_config(config)

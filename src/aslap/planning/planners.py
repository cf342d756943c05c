"""Planners: choose the moving robots' next cells (search, not scoring).

Every planner is batched: it plans B missions at once from their beliefs, and a mission's
moves do not depend on the missions planned with it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray

from aslap.planning.budget import Budget
from aslap.planning.goals import Goal, goal_score
from aslap.planning.objectives import Objective, make_objective
from aslap.planning.ties import argmax_tied
from aslap.world.grid import Grid

if TYPE_CHECKING:
    from aslap.belief.team import Team, TeamBelief
    from aslap.config import MissionConfig

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


class Planner(Protocol):
    """Chooses the next cells of the robots that move.

    ``positions`` (B, N): every robot's cell in each mission; ``robots`` (N',): the
    robots that move now (default: all). Returns (B, N): the new cells, the robots that
    do not move unchanged. Randomness (if any) comes from ``rngs``, one generator per
    mission, the planner's own stream (never the sensor-noise stream). ``budget``: the
    robots' distance budgets; only moves it allows are made (a robot with none stays).
    """

    #: MissionConfig fields (besides ``planner``) this planner reads.
    options: ClassVar[tuple[str, ...]]
    #: Whether it reads φ̂ at every cell (not only at its candidates) to decide.
    reads_every_cell: ClassVar[bool]

    def plan(
        self,
        belief: TeamBelief,
        team: Team,
        positions: IntArray,
        grid: Grid,
        rngs: list[np.random.Generator],
        robots: IntArray | None = None,
        budget: Budget | None = None,
    ) -> IntArray: ...


def movers(positions: IntArray, robots: IntArray | None) -> IntArray:
    """The moving robots' indices, shape (N',)."""
    N = positions.shape[1]
    return np.arange(N, dtype=np.int64) if robots is None else np.asarray(robots, dtype=np.int64)


def neighbour_candidates(
    grid: Grid,
    cells: IntArray,
    budget: Budget | None = None,
    robots: IntArray | None = None,
) -> tuple[IntArray, NDArray[np.bool_]]:
    """The 8 neighbours of cells (B, k) as (B, k, 8) water cells, and which are valid:
    water, and with a ``budget`` allowed for the ``robots`` (k,) standing there.

    Invalid slots (off the grid or land) hold the robot's own cell, so every candidate is
    a water cell that can be scored; mask them with the second array.
    """
    cand = grid.neighbours[cells]
    valid = cand >= 0
    if budget is not None:
        valid = budget.allowed(cells, robots)
    return np.where(cand >= 0, cand, cells[..., None]), valid


class MyopicPlanner:
    """The paper's planner (Sec. IV-B): each robot moves to the one of its 8 neighbour
    cells inside the water with the largest score.

    All robots that move together choose from the same belief. Neighbours whose scores
    tie (:mod:`aslap.planning.ties`) are chosen between at random from the mission's
    planning stream. A robot with no water neighbour stays where it is.

    Parameters
    ----------
    objective : Objective
        The score of a candidate cell (:class:`~aslap.planning.objectives.TotalVariance`
        in the paper).
    goal : Goal, optional
        A goal other than the map: candidates are scored by the straddle rule for it
        (:meth:`~aslap.planning.goals.GoalScore.straddle`) instead of ``objective``.
    """

    options: ClassVar[tuple[str, ...]] = ("objective",)
    reads_every_cell: ClassVar[bool] = False

    def __init__(self, objective: Objective, goal: Goal | None = None):
        self.objective = objective
        self.goal = goal

    @classmethod
    def from_config(cls, config: MissionConfig) -> MyopicPlanner:
        return cls(make_objective(config.objective), Goal.planned(config))

    def plan(
        self,
        belief: TeamBelief,
        team: Team,
        positions: IntArray,
        grid: Grid,
        rngs: list[np.random.Generator],
        robots: IntArray | None = None,
        budget: Budget | None = None,
    ) -> IntArray:
        positions = np.asarray(positions, dtype=np.int64)
        robots = movers(positions, robots)
        here = positions[:, robots]  # (B, k)
        cand, valid = neighbour_candidates(grid, here, budget, robots)
        score = goal_score(self.goal, belief)
        if score is None:
            values = np.asarray(self.objective(belief, team, cand, robots), dtype=np.float64)
        else:
            values = score.straddle(cand)
        values[~valid] = -np.inf
        best = argmax_tied(values, rngs)  # (B, k): ties at random
        B, k = best.shape
        nxt = cand[np.arange(B)[:, None], np.arange(k)[None, :], best]
        out = positions.copy()
        out[:, robots] = np.where(valid.any(axis=2), nxt, here)
        return out

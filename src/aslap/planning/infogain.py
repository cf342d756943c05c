"""Sensor-aware planning: each robot scores a neighbour cell by the expected reduction of
φ̂'s reducible variance that *its own* sensor's reading there would bring (with h_s,
through the pseudo-readings it would make too), and the team chooses one after another.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import NDArray

from aslap.planning.budget import Budget
from aslap.planning.gain import SiteSet, latent_slopes
from aslap.planning.goals import Goal, GoalScore, goal_score
from aslap.planning.planners import movers, neighbour_candidates
from aslap.planning.ties import argmax_tied
from aslap.world.grid import Grid

if TYPE_CHECKING:
    from aslap.belief.team import Team, TeamBelief
    from aslap.config import MissionConfig

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


def pick_order(gains: Array, todo: NDArray[np.bool_], rngs: list[np.random.Generator]) -> IntArray:
    """Per mission, the robot still to choose (``todo`` (B, R)) with the largest best
    gain (B, R), robots whose gains tie chosen between at random; a robot with no move
    at all (gain −inf) still comes before those done."""
    lowest = -np.finfo(np.float64).max
    return argmax_tied(np.where(todo, np.maximum(gains, lowest), -np.inf), rngs)


class InfoGainPlanner:
    """Each robot moves to the neighbour cell where its own sensor's reading has the
    largest expected gain, G_r(c) = Σ_x Σ_t D_t(x) ΔV_t(x | r reads at c) over every
    water cell (:mod:`aslap.planning.gain`); robots choose one after another, the one
    with the largest gain first, each on a variance-only fantasy of the picks before it.
    Ties (:mod:`aslap.planning.ties`), of cells and of the robots' order, are broken at
    random from the planner's own stream.

    The latent sensitivities D_t are the live belief's for every robot of the step (the
    fantasies condition the covariances exactly, not D): recomputing D on each fantasy
    changed no measured median (40 trials on Lac Hertel, both conditions) at twice the
    cost.

    With a goal other than the map, a reading's gain is the expected fall of the goal's
    misclassified mass (:class:`~aslap.planning.goals.GoalScore`) from the same falls
    of variance, cell by cell, each robot's on top of those chosen before it.

    Parameters
    ----------
    coordinate : bool
        Choose one after another (default); False: every robot on the live belief.
    goal : Goal, optional
        What the gains are for (None or the map: φ̂'s reducible variance).
    """

    options: ClassVar[tuple[str, ...]] = ()
    reads_every_cell: ClassVar[bool] = True  # the gain is summed over every water cell

    def __init__(self, coordinate: bool = True, goal: Goal | None = None):
        self.coordinate = coordinate
        self.goal = goal

    @classmethod
    def from_config(cls, config: MissionConfig) -> InfoGainPlanner:
        return cls(goal=Goal.planned(config))

    @staticmethod
    def _gains(sites: SiteSet, D: Array, score: GoalScore | None) -> Array:
        """Each reading's gain on its own (B, k): φ̂'s reducible variance, or a goal's."""
        if score is None:
            return sites.gains(D)
        return score.total(sites.variance_falls(D, score.cols))

    def candidates(
        self,
        belief: TeamBelief,
        team: Team,
        positions: IntArray,
        robots: IntArray,
        grid: Grid,
        budget: Budget | None = None,
    ) -> tuple[IntArray, NDArray[np.bool_], SiteSet]:
        """The movers' neighbour cells (B, R, 8), which are valid, and their readings."""
        here = positions[:, robots]
        cand, valid = neighbour_candidates(grid, here, budget, robots)
        B, R, M = cand.shape
        kinds = np.broadcast_to(np.repeat(team.sensors[robots], M), (B, R * M))
        return cand, valid, SiteSet(belief, kinds, cand.reshape(B, -1))

    def scores(
        self,
        belief: TeamBelief,
        team: Team,
        positions: IntArray,
        grid: Grid,
        robots: IntArray | None = None,
        budget: Budget | None = None,
    ) -> Array:
        """Each mover's gain at each of its neighbour cells, on the live belief:
        (B, R, 8), −inf where a neighbour is not water (or not allowed)."""
        positions = np.asarray(positions, dtype=np.int64)
        robots = movers(positions, robots)
        cand, valid, sites = self.candidates(belief, team, positions, robots, grid, budget)
        D = latent_slopes(belief)
        score = goal_score(self.goal, belief, sites, D)
        gains = self._gains(sites, D, score).reshape(cand.shape)
        return np.where(valid, gains, -np.inf)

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
        cand, valid, sites = self.candidates(belief, team, positions, robots, grid, budget)
        D = latent_slopes(belief)
        score = goal_score(self.goal, belief, sites, D)
        B, R, M = cand.shape
        bi = np.arange(B)
        out = positions.copy()
        todo = np.ones((B, R), dtype=bool)
        for _ in range(R):
            gains = np.where(valid, self._gains(sites, D, score).reshape(B, R, M), -np.inf)
            best = argmax_tied(gains, rngs)  # (B, R)
            moves = np.take_along_axis(cand, best[..., None], axis=-1)[..., 0]
            moves = np.where(valid.any(axis=-1), moves, positions[:, robots])
            if not self.coordinate:
                out[:, robots] = moves
                break
            top = np.take_along_axis(gains, best[..., None], axis=-1)[..., 0]
            pick = pick_order(top, todo, rngs)
            out[bi, robots[pick]] = moves[bi, pick]
            todo[bi, pick] = False
            if not todo.any():
                break  # the last robot has chosen: nobody reads a fantasy of its pick
            if score is None:
                sites.condition((pick * M + best[bi, pick])[:, None])
            else:  # the picks' falls: what the next robots' scores build on
                score.commit(sites.condition((pick * M + best[bi, pick])[:, None], D))
        return out

"""Receding-horizon planning: each robot scores every path of K moves over its 8
neighbours by the joint gain of reading along it, takes the first move of the best, and
replans at the next step. Because a GP's covariance does not depend on the values read,
a path's joint gain is deterministic (:meth:`SiteSet.subset_gains`).

When the robot's neighbourhood is exhausted (the best reading it can reach within K
moves is tiny against the best one anywhere), it heads for that cell along the shortest
water path instead, so it does not wander in a known region.
"""

from __future__ import annotations

from functools import cache
from itertools import product
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import NDArray

from aslap.planning.budget import Budget
from aslap.planning.gain import SiteSet, latent_slopes
from aslap.planning.goals import Goal, goal_score
from aslap.planning.infogain import pick_order
from aslap.planning.planners import movers
from aslap.planning.ties import argmax_tied, argmin_tied
from aslap.world.grid import OFFSETS, Grid

if TYPE_CHECKING:
    from aslap.belief.team import Team, TeamBelief
    from aslap.config import MissionConfig

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Fall back to the best cell anywhere when the best reading within reach gains less than
#: this share of it (pointwise gains, see LookaheadPlanner).
FALLBACK_SHARE = 0.1


def path_offsets(depth: int) -> tuple[IntArray, IntArray]:
    """Every sequence of ``depth`` moves over the 8 neighbours: the (row, col) offsets
    the paths can reach, (W, 2), and each path as indices into them, (8^depth, depth)."""
    steps = np.array(OFFSETS, dtype=np.int64)
    paths = np.array(list(product(range(8), repeat=depth)), dtype=np.int64).reshape(-1, depth)
    reach = np.cumsum(steps[paths], axis=1)  # (P, K, 2)
    window, index = np.unique(reach.reshape(-1, 2), axis=0, return_inverse=True)
    return window, index.reshape(paths.shape)


@cache
def path_lengths(depth: int, dx: float, dy: float) -> Array:
    """Each path of :func:`path_offsets` (same order) in metres on cells of ``dx`` by
    ``dy``: the sum of its moves' lengths, a side or a diagonal each, (8^depth,)."""
    steps = np.array(OFFSETS, dtype=np.float64) * [dy, dx]
    paths = np.array(list(product(range(8), repeat=depth)), dtype=np.int64).reshape(-1, depth)
    return np.hypot(steps[paths, 0], steps[paths, 1]).sum(axis=1)


class LookaheadPlanner:
    """A receding-horizon plan of ``depth`` moves per robot (``--lookahead-depth K``).

    Each robot scores its 8^K paths of moves over water by the joint gain of the K
    readings along them (the same gain as :class:`~aslap.planning.infogain.InfoGainPlanner`,
    jointly: a path that returns to a known place gains nothing twice) and moves to the
    first cell of the best; robots choose one after another on variance-only fantasies
    of the whole paths chosen before them. At depth 1 this is the info-gain planner.

    If the largest pointwise gain a robot can reach within K moves, D_s v_s² / (v_s + ν_s)
    for its own field s, is below FALLBACK_SHARE of the largest anywhere, the robot moves
    one step along the shortest water path towards that cell instead.

    With a distance budget only paths that end where the robot can still get home are
    scored (:meth:`Budget.paths_allowed`), so the way home is planned like any other
    path and samples where it gains most; the step towards a far cell is taken only if
    the budget allows it. Near the end, when no path of K moves fits any more but a
    move does, the robot takes the allowed neighbour of largest pointwise gain.

    With a goal other than the map, a path's gain is the expected fall of the goal's
    misclassified mass from the joint falls of variance along it, cell by cell
    (:meth:`SiteSet.subset_scores`, :class:`~aslap.planning.goals.GoalScore`), each
    robot's on top of the paths chosen before it; the pointwise gains are the fall at
    the cell read alone.

    Parameters
    ----------
    depth : int
        K, moves per plan.
    coordinate : bool
        Choose one after another (default); False: every robot on the live belief.
    fallback_share : float
        The share below which a robot heads for the best cell anywhere (0: never).
    goal : Goal, optional
        What the gains are for (None or the map: φ̂'s reducible variance).
    """

    options: ClassVar[tuple[str, ...]] = ("lookahead_depth",)
    reads_every_cell: ClassVar[bool] = True
    default_depth = 2

    def __init__(
        self,
        depth: int = default_depth,
        coordinate: bool = True,
        fallback_share: float = FALLBACK_SHARE,
        goal: Goal | None = None,
    ):
        self.depth = depth
        self.coordinate = coordinate
        self.fallback_share = fallback_share
        self.goal = goal
        self._window, self._paths = path_offsets(depth)

    @classmethod
    def from_config(cls, config: MissionConfig) -> LookaheadPlanner:
        return cls(config.lookahead_depth, goal=Goal.planned(config))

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
        B, R = positions.shape[0], len(robots)
        W = len(self._window)
        here = positions[:, robots]  # (B, R)
        cells, inside = self._reach(grid, here)  # (B, R, W)
        sensors = team.sensors[robots]
        kinds = np.broadcast_to(np.repeat(sensors, W), (B, R * W))
        sites = SiteSet(belief, kinds, cells.reshape(B, -1))
        D = latent_slopes(belief)
        score = goal_score(self.goal, belief, sites, D)
        valid = inside[:, :, self._paths].all(axis=-1)  # (B, R, P): every move on water
        point = self._pointwise(belief, team, D, sensors)  # (B, R, n)
        if score is not None:
            point = score.cells(point)
        far = self._fallback(point, cells, inside, self.fallback_share)  # (B, R)
        toward = self._towards(grid, here, point, far, rngs)  # (B, R) next cells, where far
        single = np.zeros((B, R), dtype=bool)  # robots making one chosen move, not a path
        if budget is not None:
            valid, far, toward, single = self._within(
                budget, grid, robots, here, cells, point, valid, far, toward, rngs
            )

        bi = np.arange(B)
        out = positions.copy()
        todo = np.ones((B, R), dtype=bool)
        for _ in range(R):
            # Only the robots still to choose are scored (a mission's own order).
            gains = np.full((B, R, len(self._paths)), -np.inf)
            order = np.argsort(~todo, axis=1, kind="stable")[:, : int(todo[0].sum())]
            block = order[:, :, None] * W + np.arange(W)  # (B, J, W): their windows
            if score is None:  # (B, J, P), all of them at once
                g = sites.subset_gains(D, block, self._paths)
            else:
                g = sites.subset_scores(D, block, self._paths, score.total, score.cols)
            gains[bi[:, None], order] = np.where(valid[bi[:, None], order], g, -np.inf)
            best = argmax_tied(gains, rngs)  # (B, R)
            top = np.take_along_axis(gains, best[..., None], axis=-1)[..., 0]
            path = self._paths[best]  # (B, R, K) window indices
            first = np.take_along_axis(cells, path[..., :1], axis=-1)[..., 0]
            stuck = ~valid.any(axis=-1)
            moves = np.where(far | single, toward, np.where(stuck, here, first))
            if not self.coordinate:
                out[:, robots] = moves
                break
            pick = pick_order(np.where(far, -np.inf, top), todo, rngs)
            out[bi, robots[pick]] = moves[bi, pick]
            todo[bi, pick] = False
            if not todo.any():
                break  # the last robot has chosen: nobody reads a fantasy of its path
            # Fantasise the chosen path's readings (a fallback robot: its next cell only).
            chosen = path[bi, pick]  # (B, K)
            toward_slot = self._slot_of(cells[bi, pick], toward[bi, pick])
            one = (far | single)[bi, pick]
            chosen = np.where(one[:, None], toward_slot[:, None], chosen)
            if score is None:
                sites.condition(pick[:, None] * W + chosen)
            else:  # the picks' falls: what the next robots' scores build on
                score.commit(sites.condition(pick[:, None] * W + chosen, D))
        return out

    def _within(
        self,
        budget: Budget,
        grid: Grid,
        robots: IntArray,
        here: IntArray,
        cells: IntArray,
        point: Array,
        valid: NDArray[np.bool_],
        far: NDArray[np.bool_],
        toward: IntArray,
        rngs: list[np.random.Generator],
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_], IntArray, NDArray[np.bool_]]:
        """The budget's part: paths that end where the robot can still get home; the
        far step only where allowed; and, for robots with allowed moves but no path of
        K that fits, the allowed neighbour of largest pointwise gain (``single``)."""
        ends = cells[:, :, self._paths[:, -1]]  # (B, R, P): where each path ends
        valid = valid & budget.paths_allowed(
            robots, ends, path_lengths(self.depth, *grid.cell), self.depth
        )
        moves = budget.allowed(here, robots)  # (B, R, 8)
        nb = grid.neighbours[here]
        far_ok = (moves & (nb == toward[..., None])).any(axis=-1)
        far = far & far_ok
        single = ~far & ~valid.any(axis=-1) & moves.any(axis=-1)
        if single.any():
            b, r = np.nonzero(single)
            gain = np.where(
                moves[b, r], point[b[:, None], r[:, None], np.maximum(nb[b, r], 0)], -np.inf
            )
            toward = toward.copy()
            toward[b, r] = nb[b, r, argmax_tied(gain, rngs, b)]
        return valid, far, toward, single

    def _reach(self, grid: Grid, here: IntArray) -> tuple[IntArray, NDArray[np.bool_]]:
        """The window's cells around each robot (B, R, W) and which are water (the others
        hold the robot's own cell, never on a valid path)."""
        rc = grid.rowcol[here]  # (B, R, 2)
        rr = rc[..., 0, None] + self._window[:, 0]
        cc = rc[..., 1, None] + self._window[:, 1]
        rows, cols = grid.shape
        ok = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
        idx = np.where(ok, grid.index[np.clip(rr, 0, rows - 1), np.clip(cc, 0, cols - 1)], -1)
        inside = idx >= 0
        return np.where(inside, idx, here[..., None]), inside

    @staticmethod
    def _pointwise(belief: TeamBelief, team: Team, D: Array, sensors: IntArray) -> Array:
        """What a reading of each robot's own field would gain at each cell alone,
        D_s v_s² / (v_s + ν_s): (B, R, n)."""
        v = belief.zvar()[:, sensors]  # (B, R, n)
        nu = team.noise[sensors][None, :, None]
        return D[:, sensors] * v * v / (v + nu)

    @staticmethod
    def _fallback(
        point: Array, cells: IntArray, inside: NDArray[np.bool_], share: float
    ) -> NDArray[np.bool_]:
        """Whether each robot's reachable window is exhausted (its best pointwise gain
        below ``share`` of the best anywhere): (B, R)."""
        local = np.where(inside, np.take_along_axis(point, cells, axis=-1), 0.0).max(axis=-1)
        anywhere = point.max(axis=-1)
        return (anywhere > 0) & (local < share * anywhere)

    @staticmethod
    def _towards(
        grid: Grid,
        here: IntArray,
        point: Array,
        far: NDArray[np.bool_],
        rngs: list[np.random.Generator],
    ) -> IntArray:
        """Where exhausted robots go: the water neighbour on a shortest water path to the
        cell of largest pointwise gain (B, R); the others stay here (unused). Tied cells
        and tied ways are chosen between at random."""
        out = here.copy()
        if not far.any():
            return out
        b, r = np.nonzero(far)
        target = argmax_tied(point[b, r], rngs, b)
        dist = grid.distances_from(target)  # (k, n)
        nb = grid.neighbours[here[b, r]]  # (k, 8)
        d = np.where(nb >= 0, np.take_along_axis(dist, np.maximum(nb, 0), axis=1), np.inf)
        step = nb[np.arange(len(b)), argmin_tied(d, rngs, b)]
        out[b, r] = np.where(np.isfinite(d.min(axis=1)), step, here[b, r])
        return out

    def _slot_of(self, window_cells: IntArray, cell: IntArray) -> IntArray:
        """The window index holding ``cell`` for each mission (a neighbour's offset)."""
        match = window_cells == cell[:, None]
        return np.where(match.any(axis=1), match.argmax(axis=1), 0)

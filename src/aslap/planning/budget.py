"""Distance budgets and recovery cells: the moves a robot may still make.

Each robot r of mission b has a budget left ℓ (metres) and a recovery cell h. A move
from c to c' (length d) is allowed when the robot could still get home after it:

    ℓ − d ≥ dist(c', h),

dist being the shortest water path (metres, 8 neighbours, land and exclusions not
water; scipy's Dijkstra, :meth:`Grid.path_metres_from`). If ℓ ≥ dist(c, h) holds before
a move it holds after every allowed one, and a robot away from home always has one
(the first step of a shortest way home), so no mission exceeds a budget and every robot
can end at its recovery cell. A robot with no allowed move stands on its recovery cell
with too little left to go anywhere and come back: its mission has ended.

For a path of K moves it is enough to check the end: with the path's length D and its
end e, ℓ − D ≥ dist(e, h) implies the same at every cell on the way (the rest of the
path is at least the shortest way from there to e).

The mission's horizon is a budget of moves, checked the same way with the number of
moves home: a robot is home by the last step too.

Written by hand: the rule is aslap's (the planners' constraint); the distances are
scipy's.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from aslap.planning.ties import argmin_tied, tied
from aslap.world.grid import Grid

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Slack of the constraint, relative to the largest budget: sums of step lengths and
#: the shortest path's sums round differently, and a move along a shortest way home
#: must stay allowed.
SLACK = 1e-9


class Budget:
    """The budgets of B missions' N robots.

    Parameters
    ----------
    grid : Grid
    total : ndarray of shape (B, N)
        Metres each robot may travel (inf: no limit).
    home : ndarray of shape (B, N)
        Each robot's recovery cell.
    moves : int
        Moves the mission has (its horizon); :attr:`moves_left` counts them down.
    """

    def __init__(self, grid: Grid, total: Array, home: IntArray, moves: int):
        self.grid = grid
        self.total = np.asarray(total, dtype=np.float64)
        self.home = np.asarray(home, dtype=np.int64)
        self.travelled = np.zeros(self.total.shape)
        self.moves_left = int(moves)
        # Robots on their way home for good (the naive rule's turn): home, they end.
        self.returning = np.zeros(self.total.shape, dtype=bool)
        cells, inverse = np.unique(self.home, return_inverse=True)
        self._dist = grid.path_metres_from(cells)  # (u, n): to each recovery cell
        self._hops = grid.distances_from(cells)  # (u, n): moves to it
        self._row = inverse.reshape(self.home.shape)
        finite = self.total[np.isfinite(self.total)]
        self._slack = SLACK * (float(finite.max()) if len(finite) else 1.0)

    @property
    def left(self) -> Array:
        """Metres each robot has left, (B, N)."""
        return self.total - self.travelled

    def home_distance(self, cells: IntArray, robots: IntArray | None = None) -> Array:
        """The shortest water path from each robot's cell (B, R) to its recovery cell."""
        rows = self._row if robots is None else self._row[:, robots]
        return self._dist[rows, cells]

    def home_moves(self, cells: IntArray, robots: IntArray | None = None) -> Array:
        """The fewest moves from each robot's cell (B, R) to its recovery cell."""
        rows = self._row if robots is None else self._row[:, robots]
        return self._hops[rows, cells]

    def _room(self, robots: IntArray) -> Array:
        """What each of the robots may still spend beyond its way home, (B, R, 1)."""
        return (self.left[:, robots] + self._slack)[..., None]

    def allowed(self, here: IntArray, robots: IntArray) -> NDArray[np.bool_]:
        """Which of their 8 neighbour moves (the order of ``grid.neighbours``) the robots
        (R,) at ``here`` (B, R) may make: (B, R, 8), False where there is no water."""
        nb = self.grid.neighbours[here]  # (B, R, 8)
        steps = self.grid.step_metres[here]
        rows = self._row[:, robots][..., None]
        home = self._dist[rows, np.maximum(nb, 0)]
        hops = self._hops[rows, np.maximum(nb, 0)]
        return (nb >= 0) & (steps + home <= self._room(robots)) & (hops <= self.moves_left - 1)

    def paths_allowed(
        self, robots: IntArray, ends: IntArray, lengths: Array, depth: int
    ) -> NDArray[np.bool_]:
        """Whether paths of ``depth`` moves ending at cells ``ends`` (B, R, P) after
        ``lengths`` (P,) metres keep the robots (R,) within their budgets: (B, R, P)."""
        rows = self._row[:, robots][..., None]
        metres = lengths + self._dist[rows, ends] <= self._room(robots)
        return metres & (self._hops[rows, ends] <= self.moves_left - depth)

    def way_home(
        self, here: IntArray, robots: IntArray, rngs: list[np.random.Generator] | None = None
    ) -> IntArray:
        """The first cell of a shortest way home for each robot (B, R) (its own cell
        when it is home). Ways of the same length (:mod:`aslap.planning.ties`) are
        chosen between at random with ``rngs`` (one per mission), or, without, the first
        of them in the order of the neighbours (a way shown to a crew stays put)."""
        nb = self.grid.neighbours[here]
        rows = self._row[:, robots][..., None]
        via = self.grid.step_metres[here] + self._dist[rows, np.maximum(nb, 0)]  # inf: land
        if rngs is None:
            choice = np.argmax(tied(-via), axis=-1)
        else:
            choice = argmin_tied(via, rngs)
        first = np.take_along_axis(nb, choice[..., None], axis=-1)[..., 0]
        at_home = here == self.home[:, robots]
        return np.where(at_home, here, first)

    def path_home(self, mission: int, robot: int, cell: int) -> list[int]:
        """The cells of a shortest water way home from ``cell`` for one robot of one
        mission, the recovery cell last (empty when it is home); of ways of the same
        length, the first in the order of the neighbours, as :meth:`way_home` without
        generators."""
        dist = self._dist[self._row[mission, robot]]
        home, c, out = int(self.home[mission, robot]), int(cell), []
        while c != home and len(out) < self.grid.n_cells and np.isfinite(dist[c]):
            nb = self.grid.neighbours[c]
            c = int(nb[np.argmax(tied(-(self.grid.step_metres[c] + dist[np.maximum(nb, 0)])))])
            out.append(c)
        return out

    def ended(self, here: IntArray) -> NDArray[np.bool_]:
        """Robots (B, N) whose missions are over: with no allowed move left (so home),
        or home after turning home for good."""
        stuck = ~self.allowed(here, np.arange(here.shape[1])).any(axis=-1)
        return stuck | (self.returning & (here == self.home))

    def moved(self, before: IntArray, after: IntArray) -> None:
        """Charge the moves from ``before`` to ``after`` (both (B, N))."""
        self.travelled += self.grid.move_metres(before, after)

    def step_done(self) -> None:
        """One of the mission's moves has been made (by every robot that moves)."""
        self.moves_left -= 1

"""Distance budgets of a field session's boats (``session new --budget``).

A boat's distance is what it covered: the path of its fixes in time order, from its
start cell's centre, so a boat that stops short or goes the long way round is charged
what it did; in flight, what its whole position stream covered where that is more
(``Session.stream_m``, measured by ``aslap fly``, GPS jitter filtered). The planner
takes each boat's budget less its reserve (:class:`aslap.planning.budget.Budget`), so
the waypoints keep the way home in hand. A boat is *heading home* once no move off a
shortest way home fits any more: its waypoint is then the first cell of that way (its
whole way, for ``fly --command mission``). A boat *home for good* stands on its
recovery cell with no move that fits.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from aslap.config import MissionConfig
from aslap.errors import InputError
from aslap.planning.budget import SLACK, Budget
from aslap.sim.budgets import recovery_cells, robot_budgets
from aslap.world.grid import Grid
from aslap.world.scenario import World

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The reserve when ``--reserve`` is not given: this share of each boat's budget.
RESERVE_SHARE = 0.1


class BoatBudgets:
    """The budgets, recovery cells and reserves of a session's N boats; a budget
    shorter than a boat's way home from its start plus its reserve is refused."""

    def __init__(self, world: World, config: MissionConfig, start_cells: IntArray):
        self.grid: Grid = world.grid
        N = len(start_cells)
        self.budget_m = robot_budgets(config, N)
        self.home = recovery_cells(world, config, np.asarray(start_cells)[None, :])[0]
        self._home_dist = self.grid.path_metres_from(self.home)  # (N, n)
        share = RESERVE_SHARE * self.budget_m
        reserve = share if config.reserve is None else np.full(N, config.reserve)
        self.reserve_m = np.where(np.isfinite(self.budget_m), reserve, 0.0)
        need = self.home_metres(start_cells)
        for r in np.flatnonzero(~(need + self.reserve_m <= self.budget_m)).tolist():
            if not np.isfinite(need[r]):
                raise InputError(f"robot {r}: its recovery cell cannot be reached by water")
            raise InputError(
                f"robot {r}: budget {self.budget_m[r]:.0f} m is below the distance from its "
                f"start to its recovery cell ({need[r]:.0f} m) plus the reserve "
                f"({self.reserve_m[r]:.0f} m)"
            )

    def home_metres(self, cells: IntArray) -> Array:
        """Each boat's shortest water way from ``cells`` (N,) to its recovery cell."""
        return self._home_dist[np.arange(len(self.home)), cells]

    def live(self, covered: Array) -> Budget:
        """The budgets as the planner takes them: each boat's budget less its reserve,
        the metres ``covered`` (N,) already, its recovery cell (no bound on the steps)."""
        b = Budget(self.grid, (self.budget_m - self.reserve_m)[None, :], self.home[None, :], 2**62)
        b.travelled[0] = covered
        return b

    def states(self, budget: Budget, here: IntArray) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """Which boats at ``here`` (N,) are heading home (away from it, no move off a
        shortest way home allowed) and which are home for good, (N,) each."""
        everyone = np.arange(len(here))
        allowed = budget.allowed(here[None, :], everyone)[0]  # (N, 8)
        nb = self.grid.neighbours[here]
        via = self.grid.step_metres[here] + self._home_dist[everyone[:, None], np.maximum(nb, 0)]
        home = self._home_dist[everyone, here]
        detour = via > home[:, None] * (1 + SLACK) + SLACK  # off every shortest way
        at_home = here == self.home
        return ~at_home & ~(allowed & detour).any(axis=-1), at_home & ~allowed.any(axis=-1)

    def status(self, here: IntArray, covered: Array) -> list[dict]:
        """Per boat: its budget, budget left, distance home and reserve (metres), and
        whether it is heading home or home for good."""
        heading, ended = self.states(self.live(covered), here)
        left, home = self.budget_m - covered, self.home_metres(here)
        out = []
        for r in range(len(here)):
            finite = bool(np.isfinite(self.budget_m[r]))
            out.append(
                {
                    "budget_m": float(self.budget_m[r]) if finite else None,
                    "budget_left_m": float(left[r]) if finite else None,
                    "home_m": float(home[r]),
                    "reserve_m": float(self.reserve_m[r]),
                    "heading_home": bool(heading[r]),
                    "home_for_good": bool(ended[r]),
                }
            )
        return out

    def steer(self, budget: Budget, here: IntArray, nxt: IntArray) -> tuple[IntArray, list[str]]:
        """The planner's next cells ``nxt`` (N,) with boats heading home sent the first
        cell of a shortest way home and boats home for good kept there, and a line on
        each to print as it is (``note: …``; ``warning: …`` for a boat beyond its
        budget)."""
        everyone = np.arange(len(here))
        heading, ended = self.states(budget, here)
        way = budget.way_home(here[None, :], everyone)[0]
        nxt = np.where(heading, way, np.where(ended, self.home, nxt))
        left, home = self.budget_m - budget.travelled[0], self.home_metres(here)
        notes = [
            f"note: robot {r} is home with {left[r]:.0f} m left: too little to go anywhere "
            "and back; its mission is over"
            for r in np.flatnonzero(ended).tolist()
        ]
        for r in np.flatnonzero(heading).tolist():
            if left[r] < home[r]:
                notes.append(
                    f"warning: robot {r} has covered more than planned ({left[r]:.0f} m left, "
                    f"{home[r]:.0f} m home): sent home"
                )
            else:
                notes.append(
                    f"note: robot {r}: {left[r]:.0f} m left, {home[r]:.0f} m home and a "
                    f"{self.reserve_m[r]:.0f} m reserve: heading home"
                )
        return nxt, notes


def covered_metres(log: pd.DataFrame, xy: tuple[Array, Array], start_xy: Array) -> Array:
    """Metres each of the N boats covered (N,): from its start ``start_xy`` (N, 2)
    through the fixes of ``log`` (``robot``, ``time``; ``xy`` the fixes in metres) in
    time order."""
    out = np.zeros(len(start_xy))
    if not len(log):
        return out
    order = np.argsort(log["time"].to_numpy(), kind="stable")
    robots = log["robot"].to_numpy()[order]
    x, y = xy[0][order], xy[1][order]
    for r in range(len(start_xy)):
        mine = robots == r
        px, py = np.r_[start_xy[r, 0], x[mine]], np.r_[start_xy[r, 1], y[mine]]
        out[r] = float(np.hypot(np.diff(px), np.diff(py)).sum())
    return out

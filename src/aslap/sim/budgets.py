"""A mission's distance budgets and recovery cells, from its configuration
(``--budget``, ``--budget-per-robot``, ``--recover``), checked against the world and the
starts (:class:`aslap.planning.budget.Budget` holds them during the mission)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from pyproj import Transformer

from aslap.config import MissionConfig
from aslap.errors import InputError
from aslap.planning.budget import Budget
from aslap.world.scenario import World

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


def robot_budgets(config: MissionConfig, n_robots: int) -> Array:
    """Metres each robot may travel, (N,) (inf: no limit); an unknown robot is an error."""
    total = np.full(n_robots, np.inf if config.budget is None else config.budget)
    for robot, metres in config.budget_per_robot:
        if robot >= n_robots:
            raise InputError(
                f"--budget-per-robot names robot {robot}; the team has robots 0..{n_robots - 1}"
            )
        total[robot] = metres
    return total


def recovery_cell(world: World, place: str) -> int:
    """The water cell of a ``LAT,LON`` recovery point; an error off the water (land,
    outside the area, or in an exclusion, whose cells are not water)."""
    lat, lon = (float(v) for v in place.split(","))
    x, y = Transformer.from_crs("EPSG:4326", world.survey.crs, always_xy=True).transform(lon, lat)
    g = world.grid
    col = int(np.floor((x - g.origin[0]) / g.cell[0]))
    row = int(np.floor((y - g.origin[1]) / g.cell[1]))
    inside = 0 <= row < g.shape[0] and 0 <= col < g.shape[1]
    cell = int(g.index[row, col]) if inside else -1
    if cell < 0:
        near = float(np.min(np.hypot(g.centres[:, 0] - x, g.centres[:, 1] - y)))
        raise InputError(
            f"--recover {place}: not in a water cell (land, outside the area or in an "
            f"exclusion); the nearest water cell's centre is {near:.0f} m away"
        )
    return cell


def recovery_cells(world: World, config: MissionConfig, starts: IntArray) -> IntArray:
    """Each robot's recovery cell in each mission, (B, N): its start, or a place."""
    B, N = starts.shape
    places = config.recover or ("start",)
    if len(places) not in (1, N):
        raise InputError(
            f"--recover given {len(places)} times; give it once (every robot) or once per "
            f"robot ({N})"
        )
    places = places * N if len(places) == 1 else places
    home = starts.copy()
    for r, place in enumerate(places):
        if place != "start":
            home[:, r] = recovery_cell(world, place)
    return home


def make_budget(world: World, config: MissionConfig, starts: IntArray) -> Budget | None:
    """The missions' budgets (None without one), after checking that every robot can
    get from its start to its recovery cell within its budget and the horizon."""
    if not config.has_budget:
        return None
    starts = np.asarray(starts, dtype=np.int64)
    total = np.broadcast_to(robot_budgets(config, starts.shape[1]), starts.shape)
    budget = Budget(world.grid, total, recovery_cells(world, config, starts), config.horizon)
    need = budget.home_distance(starts)
    hops = budget.home_moves(starts)
    for b, r in zip(*np.nonzero(~(need <= total) | ~(hops <= config.horizon)), strict=True):
        if not np.isfinite(need[b, r]):
            raise InputError(
                f"robot {r}: its recovery cell cannot be reached by water from its start"
            )
        if hops[b, r] > config.horizon:
            raise InputError(
                f"robot {r}: the recovery cell is {int(hops[b, r])} moves from its start, "
                f"more than the horizon ({config.horizon})"
            )
        raise InputError(
            f"robot {r}: budget {total[b, r]:.0f} m is below the distance from its start to "
            f"its recovery cell ({need[b, r]:.0f} m)"
        )
    return budget


def budgeted_move(planner, belief, team, world, plan_rngs, group, budget: Budget, pos, z, sense):
    """Algorithm 1's lines 7–13 for the robots of ``group`` under a budget (the loop of
    :func:`aslap.sim.mission.run_missions`): a robot whose mission has ended (no
    allowed move) stays and takes no reading; with ``budget_rule="turn-home"`` the
    planner chooses freely and a robot whose free move would leave it short of home
    turns home for good. Returns the new positions and readings."""
    gone = budget.ended(pos)[:, group]  # (B, k), before the move
    before = pos
    if belief.config.budget_rule == "plan":
        pos = planner.plan(belief, team, pos, world.grid, plan_rngs, group, budget)
    else:  # the naive rule: a free choice, unless it leaves the robot short of home
        free = planner.plan(belief, team, pos, world.grid, plan_rngs, group)
        here = before[:, group]
        allowed = budget.allowed(here, group)  # (B, k, 8)
        fits = (allowed & (world.grid.neighbours[here] == free[:, group, None])).any(axis=-1)
        budget.returning[:, group] |= ~fits & ~gone
        pos = free.copy()
        home = budget.way_home(here, group, plan_rngs)
        pos[:, group] = np.where(budget.returning[:, group], home, free[:, group])
        pos[:, group] = np.where(gone, here, pos[:, group])
    budget.moved(before, pos)
    z = z.copy()
    z[:, group] = sense(group, pos[:, group])  # drawn for all: the noise streams stay aligned
    belief.observe(group, pos[:, group], z[:, group], present=~gone)
    return pos, z

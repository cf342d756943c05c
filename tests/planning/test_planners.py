import numpy as np
import pytest

from aslap.planning.objectives import CellScores
from aslap.planning.planners import MyopicPlanner
from aslap.planning.registry import make_objective
from aslap.world.grid import OFFSETS, Grid


def random_grid(seed, rows=9, cols=11, p_water=0.7):
    rng = np.random.default_rng(seed)
    water = rng.uniform(size=(rows, cols)) < p_water
    water[0, 0] = water[0, 1] = True
    return Grid((0.0, 0.0), (1.0, 1.0), (rows, cols), water)


def brute_force_move(grid, scores, cell):
    """Independent oracle: enumerate the 8 (row, col) offsets by hand."""
    r, c = grid.rowcol[cell]
    best, best_score = cell, -np.inf
    for dr, dc in OFFSETS:
        rr, cc = r + dr, c + dc
        if 0 <= rr < grid.shape[0] and 0 <= cc < grid.shape[1] and grid.water[rr, cc]:
            k = grid.index[rr, cc]
            if scores[k] > best_score:
                best, best_score = k, scores[k]
    return best


class Fixed(CellScores):
    """Fixed scores that remember which candidates they were asked for."""

    def __init__(self, scores):
        super().__init__(scores)
        self.asked = []

    def __call__(self, belief, team, candidates, robots):
        self.asked.append(np.asarray(candidates))
        return super().__call__(belief, team, candidates, robots)


def choose(scores, positions, grid):
    """One mission's moves by the paper's planner under fixed scores."""
    positions = np.asarray(positions, dtype=np.int64)[None, :]
    return MyopicPlanner(Fixed(scores)).plan(None, None, positions, grid, [None])[0]


@pytest.mark.parametrize("seed", range(5))
def test_move_is_exact_argmax_over_valid_neighbours(seed):
    grid = random_grid(seed)
    rng = np.random.default_rng(100 + seed)
    scores = rng.uniform(size=grid.n_cells)
    positions = np.arange(grid.n_cells)
    moves = choose(scores, positions, grid)
    expected = [brute_force_move(grid, scores, p) for p in positions]
    np.testing.assert_array_equal(moves, expected)
    # Never leaves the water: every move is a water cell adjacent to (or equal to) the start.
    rc_from, rc_to = grid.rowcol[positions], grid.rowcol[moves]
    assert np.abs(rc_from - rc_to).max() <= 1
    assert grid.water[rc_to[:, 0], rc_to[:, 1]].all()


def test_isolated_robot_stays():
    water = np.zeros((3, 3), bool)
    water[0, 0] = water[2, 2] = True
    grid = Grid((0.0, 0.0), (1.0, 1.0), (3, 3), water)
    np.testing.assert_array_equal(choose(np.ones(2), np.array([0, 1]), grid), [0, 1])


def test_unknown_objective_lists_the_valid_ones():
    with pytest.raises(ValueError, match="valid: total, epistemic"):
        make_objective("entropy")


@pytest.mark.parametrize("seed", range(3))
def test_batched_moves_equal_moves_alone_and_score_only_water(seed):
    grid = random_grid(seed)
    rng = np.random.default_rng(seed)
    scores = rng.uniform(size=grid.n_cells)
    positions = rng.integers(0, grid.n_cells, size=(4, 3))
    objective = Fixed(scores)
    batch = MyopicPlanner(objective).plan(None, None, positions, grid, [None] * 4)
    for b in range(4):
        np.testing.assert_array_equal(batch[b], choose(scores, positions[b], grid))
    assert all((a >= 0).all() for a in objective.asked)  # only water cells are scored
    # Only the robots asked to move move.
    one = MyopicPlanner(objective).plan(None, None, positions, grid, [None] * 4, np.array([1]))
    np.testing.assert_array_equal(one[:, [0, 2]], positions[:, [0, 2]])
    np.testing.assert_array_equal(one[:, 1], batch[:, 1])

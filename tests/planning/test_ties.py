"""Ties are ties (issue 25): scores within a relative 1e-9 of the best, or 1e-15 of it
near zero, are tied, and a tie goes to a uniformly random choice from the mission's own
planning stream; two orders of one path score the same bits."""

import numpy as np
import pytest
from scipy import stats

from aslap.belief import Team, TeamBelief
from aslap.config import MissionConfig
from aslap.planning.infogain import pick_order
from aslap.planning.lookahead import LookaheadPlanner
from aslap.planning.objectives import CellScores
from aslap.planning.planners import MyopicPlanner
from aslap.planning.registry import make_objective
from aslap.planning.ties import ABSOLUTE, RELATIVE, argmax_tied, argmin_tied, tied
from aslap.world.grid import OFFSETS, Grid
from tests.planning.test_contract import belief_after_readings
from tests.planning.test_cost_checks import window_sites

SEEDS = 1600


def rngs(n, seed=0):
    return [np.random.default_rng([seed, k]) for k in range(n)]


def assert_uniform_shares(choices, options):
    """Each option's count of ``choices`` inside its two-sided 1e-4 binomial bounds
    (Bonferroni over the options), and nothing chosen outside ``options``."""
    choices = np.asarray(choices)
    assert set(np.unique(choices)) <= set(options)
    n, p = len(choices), 1 / len(options)
    lo, hi = stats.binom.ppf([0.5e-4 / len(options), 1 - 0.5e-4 / len(options)], n, p)
    for o in options:
        k = int((choices == o).sum())
        assert lo <= k <= hi, f"option {o}: {k} of {n}, bounds [{lo:.0f}, {hi:.0f}]"


def test_the_tolerance_is_relative_with_an_absolute_floor():
    top = 0.25
    v = np.array([top, top * (1 - 0.5 * RELATIVE), top * (1 - 2 * RELATIVE), -np.inf, np.nan])
    np.testing.assert_array_equal(tied(v), [True, True, False, False, False])
    near_zero = np.array([0.0, 0.5 * ABSOLUTE, -0.5 * ABSOLUTE, -2 * ABSOLUTE])
    np.testing.assert_array_equal(tied(near_zero), [True, True, True, False])
    assert not tied(np.full(3, -np.inf)).any()  # nothing to choose


def test_tied_candidates_share_the_choices_uniformly_and_the_rest_never():
    v = np.array([1.0, 3.0, 3.0 * (1 + 1e-12), 2.0, 3.0 * (1 - 1e-12), 3.0 * (1 - 1e-7)])
    best = argmax_tied(np.tile(v, (SEEDS, 1)), rngs(SEEDS))
    assert_uniform_shares(best, [1, 2, 4])
    assert argmin_tied(-v[None], rngs(1)) in (1, 2, 4)


def test_a_mission_draws_the_same_whatever_it_is_planned_with():
    rng = np.random.default_rng(3)
    v = rng.integers(0, 3, size=(6, 4, 8)).astype(float)  # many ties
    gens = rngs(6, seed=7)
    together = argmax_tied(v, gens)
    alone = [argmax_tied(v[b : b + 1], [np.random.default_rng([7, b])])[0] for b in range(6)]
    np.testing.assert_array_equal(together, np.stack(alone))
    # Rows by mission index give the same draws as the batched form.
    rows = argmax_tied(v.reshape(-1, 8), rngs(6, seed=7), np.repeat(np.arange(6), 4))
    np.testing.assert_array_equal(rows.reshape(6, 4), together)


def test_same_seed_same_choice_and_no_draw_without_a_tie():
    v = np.tile([0.0, 1.0, 1.0, 0.5], (5, 1))
    np.testing.assert_array_equal(argmax_tied(v, rngs(5, 2)), argmax_tied(v, rngs(5, 2)))
    g = [np.random.default_rng(1)]
    assert argmax_tied(np.array([[0.0, 2.0, 1.0]]), g)[0] == 1
    assert g[0].random() == np.random.default_rng(1).random()  # the stream is untouched


class Flat(CellScores):
    """Every cell scores 1, up to rounding (a relative 1e-13 jitter)."""

    def __init__(self, n):
        super().__init__(1.0 + 1e-13 * np.random.default_rng(0).uniform(size=n))


def test_the_paper_planner_shares_first_moves_among_all_tied_neighbours():
    grid = Grid((0.0, 0.0), (1.0, 1.0), (3, 3), np.ones((3, 3), bool))
    centre = grid.index[1, 1]
    pos = np.full((SEEDS, 1), centre, dtype=np.int64)
    moves = MyopicPlanner(Flat(9)).plan(None, None, pos, grid, rngs(SEEDS))[:, 0]
    assert_uniform_shares(moves, [grid.index[1 + dr, 1 + dc] for dr, dc in OFFSETS])


def test_a_symmetric_start_ties_the_four_diagonals_of_the_paper_planner(synthetic_world):
    """One reading at a cell with water all round: the latent variance is the same at
    the four diagonal neighbours (the farthest), up to rounding, so each gets a quarter
    of the first moves, whatever rounding says."""
    w, grid = synthetic_world, synthetic_world.grid
    assert np.isclose(*grid.cell, rtol=0.01)  # near-square cells
    inner = [c for c in range(grid.n_cells) if (grid.neighbours[c] >= 0).all()]
    c = inner[len(inner) // 2]
    cfg = MissionConfig(horizon=6, planner="paper", robots_per_sensor=1)
    team = Team.of(w, 1)
    belief = TeamBelief(w, team, cfg, SEEDS)
    start = np.full((SEEDS, team.n_robots), c, dtype=np.int64)
    everyone = np.arange(team.n_robots)
    belief.observe(everyone, start, w.truth[start, team.sensors[None]], first=True)
    score = make_objective(cfg.objective)(belief, team, grid.neighbours[start[:1]], everyone)
    diagonals = [k for k, (dr, dc) in enumerate(OFFSETS) if dr and dc]
    top = np.asarray(score)[0, 0]
    assert set(np.flatnonzero(tied(top))) == set(diagonals)
    moves = MyopicPlanner(make_objective(cfg.objective)).plan(
        belief, team, start, grid, rngs(SEEDS), everyone[:1]
    )[:, 0]
    assert_uniform_shares(moves, grid.neighbours[c][diagonals])


def test_robots_whose_best_gains_tie_go_first_in_turn():
    gains = np.tile([0.3, 0.7, 0.7 * (1 + 1e-11), 0.1], (SEEDS, 1))
    todo = np.ones_like(gains, dtype=bool)
    todo[:, 3] = False
    assert_uniform_shares(pick_order(gains, todo, rngs(SEEDS)), [1, 2])


@pytest.mark.parametrize("depth", [2, 3])
def test_two_orders_of_one_path_score_the_same_bits(synthetic_world, depth):
    cfg = MissionConfig(horizon=6, planner="lookahead", robots_per_sensor=2)
    starts = np.random.default_rng(5).integers(0, synthetic_world.grid.n_cells, size=(3, 4))
    team, belief, pos = belief_after_readings(synthetic_world, cfg, starts)
    planner = LookaheadPlanner(depth)
    W, sites, D = window_sites(planner, synthetic_world, team, belief, pos)
    B, R = pos.shape
    block = np.arange(R)[None, :, None] * W + np.arange(W)
    block = np.broadcast_to(block, (B, R, W))
    paths = planner._paths
    shuffled = np.random.default_rng(1).permuted(paths, axis=1)  # each path's cells reordered
    assert (shuffled != paths).any()
    a, b = sites.subset_gains(D, block, paths), sites.subset_gains(D, block, shuffled)
    assert np.isfinite(a).all() and (a > 0).all()
    assert np.array_equal(a, b)
    # Paths over one set of cells in opposite orders tie exactly (N then E, NE then W).
    groups: dict[tuple, list[int]] = {}
    for i, key in enumerate(map(tuple, np.sort(paths, axis=1))):
        groups.setdefault(key, []).append(i)
    twins = [g for g in groups.values() if len(g) > 1]
    assert twins
    for g in twins:
        assert (a[..., g] == a[..., g[:1]]).all()

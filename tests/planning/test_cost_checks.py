"""Benchmark regression checks without timing: the operation counts and the shapes that
decide a decision's cost, each with the numbers it must keep (issue 18).

- A lookahead scores every robot still to choose in one stacked call per round, and
  conditions its fantasies R − 1 times (nobody reads the last robot's): its moves are
  those of the loop that scores one robot at a time and conditions after every pick.
- Stacking blocks does not change a gain's bits (the decisions between two paths over
  the same cells in opposite orders rest on them).
- The info-gain planner conditions R − 1 times too.
- A lookahead scores each distinct set of cells once (52 of 64 paths at depth 2, 344 of
  512 at depth 3; issue 25).
"""

import numpy as np
import pytest

from aslap.config import MissionConfig
from aslap.planning.gain import SiteSet, latent_slopes
from aslap.planning.infogain import InfoGainPlanner, pick_order
from aslap.planning.lookahead import LookaheadPlanner
from aslap.planning.planners import movers
from aslap.planning.ties import argmax_tied
from tests.planning.test_contract import belief_after_readings, rngs


@pytest.fixture(params=[True, False], ids=["correlation", "independent"])
def team_state(request, synthetic_world):
    """Three missions of a team of 6 robots (3 per sensor) after two steps of readings."""
    cfg = MissionConfig(
        horizon=6, correlation=request.param, planner="lookahead", robots_per_sensor=3
    )
    starts = np.random.default_rng(5).integers(0, synthetic_world.grid.n_cells, size=(3, 6))
    team, belief, pos = belief_after_readings(synthetic_world, cfg, starts)
    return synthetic_world, team, belief, pos


class Counting:
    """Counts the calls of SiteSet's methods (and the block shapes scored)."""

    def __init__(self, monkeypatch):
        self.condition, self.blocks = 0, []
        cond, gains = SiteSet.condition, SiteSet.subset_gains

        def condition(sites, picks):
            self.condition += 1
            return cond(sites, picks)

        def subset_gains(sites, D, block, subsets):
            self.blocks.append(block.shape)
            return gains(sites, D, block, subsets)

        monkeypatch.setattr(SiteSet, "condition", condition)
        monkeypatch.setattr(SiteSet, "subset_gains", subset_gains)


def one_robot_at_a_time(planner, belief, team, positions, grid, plan_rngs):
    """LookaheadPlanner.plan as it was before the robots were stacked: each robot's
    paths scored by their own call, the fantasy conditioned after every pick (the last
    included)."""
    robots = movers(positions, None)
    B, R = positions.shape[0], len(robots)
    W = len(planner._window)
    here = positions[:, robots]
    cells, inside = planner._reach(grid, here)
    kinds = np.broadcast_to(np.repeat(team.sensors[robots], W), (B, R * W))
    sites = SiteSet(belief, kinds, cells.reshape(B, -1))
    D = latent_slopes(belief)
    valid = inside[:, :, planner._paths].all(axis=-1)
    point = planner._pointwise(belief, team, D, team.sensors[robots])
    far = planner._fallback(point, cells, inside, planner.fallback_share)
    toward = planner._towards(grid, here, point, far, plan_rngs)
    bi = np.arange(B)
    out = positions.copy()
    todo = np.ones((B, R), dtype=bool)
    for _ in range(R):
        gains = np.full((B, R, len(planner._paths)), -np.inf)
        order = np.argsort(~todo, axis=1, kind="stable")[:, : int(todo[0].sum())]
        for j in range(order.shape[1]):
            robot = order[:, j]
            block = robot[:, None] * W + np.arange(W)
            g = sites.subset_gains(D, block, planner._paths)
            gains[bi, robot] = np.where(valid[bi, robot], g, -np.inf)
        best = argmax_tied(gains, plan_rngs)
        top = np.take_along_axis(gains, best[..., None], axis=-1)[..., 0]
        path = planner._paths[best]
        first = np.take_along_axis(cells, path[..., :1], axis=-1)[..., 0]
        stuck = ~valid.any(axis=-1)
        moves = np.where(far, toward, np.where(stuck, here, first))
        pick = pick_order(np.where(far, -np.inf, top), todo, plan_rngs)
        out[bi, robots[pick]] = moves[bi, pick]
        todo[bi, pick] = False
        chosen = path[bi, pick]
        slot = planner._slot_of(cells[bi, pick], toward[bi, pick])
        chosen = np.where(far[bi, pick][:, None], slot[:, None], chosen)
        sites.condition(pick[:, None] * W + chosen)
    return out


def window_sites(planner, world, team, belief, pos):
    """Every robot's window of ``planner`` as one SiteSet, and φ̂'s slopes: (W, sites, D)."""
    W = len(planner._window)
    cells, _ = planner._reach(world.grid, pos)
    B, R = pos.shape
    kinds = np.broadcast_to(np.repeat(team.sensors, W), (B, R * W))
    return W, SiteSet(belief, kinds, cells.reshape(B, -1)), latent_slopes(belief)


def test_stacked_blocks_have_the_bits_of_blocks_scored_alone(team_state):
    world, team, belief, pos = team_state
    planner = LookaheadPlanner()
    W, sites, D = window_sites(planner, world, team, belief, pos)
    B, R = pos.shape
    order = np.stack([np.random.default_rng(b).permutation(R) for b in range(B)])
    block = order[:, :, None] * W + np.arange(W)  # (B, R, W), another order per mission
    stacked = sites.subset_gains(D, block, planner._paths)
    alone = np.stack([sites.subset_gains(D, block[:, j], planner._paths) for j in range(R)], axis=1)
    assert stacked.shape == (B, R, len(planner._paths))
    assert np.isfinite(stacked).all() and (stacked > 0).any()
    assert np.array_equal(stacked, alone)


def test_a_lookahead_scores_each_round_in_one_call_and_skips_the_last_fantasy(
    team_state, monkeypatch
):
    world, team, belief, pos = team_state
    planner = LookaheadPlanner()
    expected = one_robot_at_a_time(planner, belief, team, pos, world.grid, rngs(len(pos)))
    count = Counting(monkeypatch)
    moves = planner.plan(belief, team, pos, world.grid, rngs(len(pos)))
    R, W = team.n_robots, len(planner._window)
    assert count.condition == R - 1
    assert count.blocks == [(len(pos), R - r, W) for r in range(R)]
    assert np.array_equal(moves, expected)
    assert (moves != pos).any()


def test_info_gain_conditions_once_per_robot_but_the_last(team_state, monkeypatch):
    world, team, belief, pos = team_state
    planner = InfoGainPlanner()
    # The loop as it was: a fantasy after every pick, the last one's included.
    robots = movers(pos, None)
    cand, valid, sites = planner.candidates(belief, team, pos, robots, world.grid)
    D = latent_slopes(belief)
    B, R, M = cand.shape
    bi, plan_rngs = np.arange(B), rngs(B)
    expected, todo = pos.copy(), np.ones((B, R), dtype=bool)
    for _ in range(R):
        gains = np.where(valid, sites.gains(D).reshape(B, R, M), -np.inf)
        best = argmax_tied(gains, plan_rngs)
        moves = np.take_along_axis(cand, best[..., None], axis=-1)[..., 0]
        top = np.take_along_axis(gains, best[..., None], axis=-1)[..., 0]
        pick = pick_order(top, todo, plan_rngs)
        expected[bi, robots[pick]] = moves[bi, pick]
        todo[bi, pick] = False
        sites.condition((pick * M + best[bi, pick])[:, None])
    count = Counting(monkeypatch)
    got = planner.plan(belief, team, pos, world.grid, rngs(B))
    assert count.condition == R - 1
    assert np.array_equal(got, expected)
    assert (got != pos).any()


@pytest.mark.parametrize(("depth", "sets"), [(2, 52), (3, 344)])
def test_a_lookahead_scores_each_set_of_cells_once(team_state, monkeypatch, depth, sets):
    """8^K paths, but paths over the same cells share one score: 52 sets at depth 2,
    344 at depth 3 are scored (the canonical order of issue 25)."""
    world, team, belief, pos = team_state
    scored = []
    inner = SiteSet._subset_gains

    def counting(sites, D, block, subsets):
        scored.append(len(subsets))
        return inner(sites, D, block, subsets)

    monkeypatch.setattr(SiteSet, "_subset_gains", counting)
    planner = LookaheadPlanner(depth)
    assert len(planner._paths) == 8**depth
    planner.plan(belief, team, pos, world.grid, rngs(len(pos)))
    assert scored and set(scored) == {sets}

"""The contract every registered planner keeps (one base test class, GPyTorch-style):
batched equals alone, only water neighbours (or staying), the live belief untouched by
planning, and the same seed giving the same moves."""

import copy

import numpy as np
import pytest

from aslap.belief import Team, TeamBelief
from aslap.config import MissionConfig
from aslap.planning.registry import PLANNERS, make_planner


def configs():
    out = []
    for name in PLANNERS:
        for corr in (True, False):
            out.append(
                MissionConfig(horizon=6, planner=name, correlation=corr, robots_per_sensor=2)
            )
    return out


CONFIGS = configs()


def belief_after_readings(world, config, starts, first=0):
    """A batched belief that has taken the first readings and one step of readings
    (missions first, first + 1, …: each its own noise, whatever the batch)."""
    team = Team.of(world, config.robots_per_sensor)
    B = len(starts)
    noise = [np.random.default_rng([9, first + b]) for b in range(B)]
    belief = TeamBelief(world, team, config, B)
    everyone = np.arange(team.n_robots)

    def read(cells):
        z = world.truth[cells, np.broadcast_to(team.sensors, cells.shape)]
        return z + 0.01 * np.stack([g.standard_normal(cells.shape[1]) for g in noise])

    belief.observe(everyone, starts, read(starts), first=True)
    moved = np.stack([world.grid.neighbours[s].max(axis=1) for s in starts])
    moved = np.where(moved >= 0, moved, starts)
    belief.observe(everyone, moved, read(moved))
    return team, belief, moved


def rngs(B, seed=1):
    return [np.random.default_rng([seed, b]) for b in range(B)]


@pytest.mark.parametrize("config", CONFIGS, ids=[f"{c.planner}-{c.condition}" for c in CONFIGS])
class TestPlannerContract:
    def test_batched_equals_alone(self, synthetic_world, config):
        w = synthetic_world
        starts = np.random.default_rng(4).integers(0, w.grid.n_cells, size=(3, 4))
        team, belief, pos = belief_after_readings(w, config, starts)
        planner = make_planner(config)
        batch = planner.plan(belief, team, pos, w.grid, rngs(3))
        for b in range(3):
            _, alone_belief, alone_pos = belief_after_readings(w, config, starts[b : b + 1], b)
            alone = planner.plan(alone_belief, team, alone_pos, w.grid, rngs(3)[b : b + 1])
            np.testing.assert_array_equal(batch[b], alone[0])

    def test_moves_only_to_water_neighbours_or_stays(self, synthetic_world, config):
        w = synthetic_world
        starts = np.random.default_rng(5).integers(0, w.grid.n_cells, size=(4, 4))
        team, belief, pos = belief_after_readings(w, config, starts)
        nxt = make_planner(config).plan(belief, team, pos, w.grid, rngs(4))
        assert nxt.shape == pos.shape
        for b in range(4):
            for r in range(4):
                nb = w.grid.neighbours[pos[b, r]]
                assert nxt[b, r] in nb[nb >= 0] or (nxt[b, r] == pos[b, r] and (nb < 0).all())

    def test_planning_leaves_the_live_belief_unchanged(self, synthetic_world, config):
        w = synthetic_world
        starts = np.random.default_rng(6).integers(0, w.grid.n_cells, size=(2, 4))
        team, belief, pos = belief_after_readings(w, config, starts)
        before = [(f.mean.copy(), f.var.copy(), f.n_observations) for f in belief.fields]
        h_before = copy.deepcopy(belief.h)
        make_planner(config).plan(belief, team, pos, w.grid, rngs(2))
        for f, (m, v, k) in zip(belief.fields, before, strict=True):
            np.testing.assert_array_equal(f.mean, m)
            np.testing.assert_array_equal(f.var, v)
            assert f.n_observations == k
        for b in range(2):
            for h0, h1 in zip(h_before[b], belief.h[b], strict=True):
                np.testing.assert_array_equal(h0.count_, h1.count_)

    def test_same_seed_same_moves(self, synthetic_world, config):
        w = synthetic_world
        starts = np.random.default_rng(7).integers(0, w.grid.n_cells, size=(2, 4))
        team, belief, pos = belief_after_readings(w, config, starts)
        planner = make_planner(config)
        a = planner.plan(belief, team, pos, w.grid, rngs(2, seed=3))
        b = planner.plan(belief, team, pos, w.grid, rngs(2, seed=3))
        np.testing.assert_array_equal(a, b)

    def test_only_the_robots_asked_to_move_move(self, synthetic_world, config):
        w = synthetic_world
        starts = np.random.default_rng(8).integers(0, w.grid.n_cells, size=(2, 4))
        team, belief, pos = belief_after_readings(w, config, starts)
        nxt = make_planner(config).plan(belief, team, pos, w.grid, rngs(2), np.array([2]))
        np.testing.assert_array_equal(nxt[:, [0, 1, 3]], pos[:, [0, 1, 3]])

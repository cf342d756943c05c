"""The sensor-aware gain against independent computations: the posterior really
conditioned on the readings, finite differences of the tables, the chain rule of joint
reductions, and depth-1 lookahead against the one-step planner."""

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aslap.config import MissionConfig
from aslap.planning.gain import SiteSet, latent_slopes
from aslap.planning.infogain import InfoGainPlanner
from aslap.planning.lookahead import LookaheadPlanner
from tests.planning.test_contract import belief_after_readings


def conditioned(belief, kinds, cells):
    """A copy of the belief really conditioned on readings (any values: the
    covariances do not depend on them). It expects the readings the original expects,
    so the pseudo-readings' errors (which depend on the reading) are the same."""
    new = copy.deepcopy(belief)
    for t, obs in enumerate(new.observations(kinds, cells, None)):
        cols = np.flatnonzero(obs.active[0])
        if len(cols):
            new.fields[t].add(obs.sites.take(cols), obs.values[:, cols], obs.noise[:, cols])
    new._latent = None
    new.expected_readings = belief.expected_readings
    return new


def test_a_readings_gain_is_the_drop_of_the_really_conditioned_variances(state):
    """Σ_t Σ_x D_t(x) ΔV_t(x): ΔV from conditioning a copy of the belief for real."""
    world, team, belief, pos = state
    D = latent_slopes(belief)
    kinds = np.repeat(team.sensors[None, :], 2, axis=0)
    cells = np.stack([world.grid.neighbours[p].max(axis=1) for p in pos])
    cells = np.where(cells >= 0, cells, pos)
    gains = SiteSet(belief, kinds, cells).gains(D)
    for r in range(team.n_robots):
        after = conditioned(belief, kinds[:, r : r + 1], cells[:, r : r + 1])
        drop = belief.zvar() - after.zvar()  # (B, S, n)
        np.testing.assert_allclose(gains[:, r], (D * drop).sum(axis=(1, 2)), rtol=1e-9)


def test_conditioning_the_candidates_equals_conditioning_the_belief(state):
    """SiteSet.condition (the planners' fantasies) against a SiteSet built on a belief
    conditioned for real on the same pick: the same gains for every other candidate."""
    world, team, belief, pos = state
    D = latent_slopes(belief)
    kinds = np.repeat(np.repeat(team.sensors, 3)[None, :], 2, axis=0)
    cells = np.random.default_rng(3).integers(0, world.grid.n_cells, size=kinds.shape)
    sites = SiteSet(belief, kinds, cells)
    pick = np.array([[1], [4]])
    sites.condition(pick)
    real = np.empty((2, kinds.shape[1]))
    for b in range(2):
        after = conditioned(belief, kinds[:, pick[b]], cells[:, pick[b]])
        real[b] = SiteSet(after, kinds, cells).gains(D)[b]
    np.testing.assert_allclose(sites.gains(D), real, rtol=1e-8, atol=1e-14)


def test_a_joint_gain_is_the_sum_of_the_sequential_ones(state):
    """Chain rule: the joint reduction of readings P = {p, q} is p's alone plus q's once
    p is known (exact for the linearised gain)."""
    world, team, belief, pos = state
    D = latent_slopes(belief)
    kinds = np.repeat(np.repeat(team.sensors, 4)[None, :], 2, axis=0)
    cells = np.random.default_rng(4).integers(0, world.grid.n_cells, size=kinds.shape)
    sites = SiteSet(belief, kinds, cells)
    block = np.broadcast_to(np.arange(kinds.shape[1]), kinds.shape)
    pairs = np.array([[0, 5], [2, 3], [6, 6]])
    joint = sites.subset_gains(D, block, pairs)
    for i, (p, q) in enumerate(pairs):
        single = SiteSet(belief, kinds, cells)
        first = single.gains(D)[:, p]
        single.condition(np.full((2, 1), p))
        np.testing.assert_allclose(joint[:, i], first + single.gains(D)[:, q], rtol=1e-9)


def test_slopes_are_the_derivative_of_the_tabulated_epistemic_variance(state):
    """D_t against a central finite difference of Var[m_g] read from the tables, taken
    inside one ln σ interval of the tables (where the interpolant is linear in ln σ)."""
    world, team, belief, pos = state
    D = latent_slopes(belief)
    mean, sd = belief.zmean(), belief.zsd()
    B, S, n = mean.shape
    cells = np.broadcast_to(np.arange(n), (B, n))
    E = world.latent_map.expectations_
    for t in range(S):
        eps = 1e-6
        up, down = sd.copy(), sd.copy()
        up[:, t] *= np.exp(eps)
        down[:, t] *= np.exp(-eps)
        hi = belief.latent_given(cells, mean, up).epistemic
        lo = belief.latent_given(cells, mean, down).epistemic
        fd = (hi - lo) / (2 * eps) / (2 * sd[:, t] ** 2)
        # Away from the tables' σ nodes (where the slope jumps) and from σ ≈ 0.
        x = np.log(np.maximum(sd[:, t], 1e-300) / E.sd_lo[t]) / E.log_step
        frac = x - np.floor(x)
        ok = (frac > 1e-3) & (frac < 1 - 1e-3) & (sd[:, t] > 2 * E.sd_lo[t])
        np.testing.assert_allclose(D[:, t][ok], fd[ok], rtol=1e-4, atol=1e-10)


@pytest.mark.parametrize("corr", [True, False])
def test_lookahead_of_depth_one_is_the_one_step_gain_planner(synthetic_world, corr):
    world = synthetic_world
    cfg = MissionConfig(horizon=6, correlation=corr, planner="info-gain", robots_per_sensor=2)
    starts = np.random.default_rng(5).integers(0, world.grid.n_cells, size=(3, 4))
    team, belief, pos = belief_after_readings(world, cfg, starts)
    gens = [np.random.default_rng(b) for b in range(3)]
    for coordinate in (False, True):
        one = InfoGainPlanner(coordinate=coordinate).plan(belief, team, pos, world.grid, gens)
        look = LookaheadPlanner(depth=1, coordinate=coordinate, fallback_share=0.0)
        np.testing.assert_array_equal(look.plan(belief, team, pos, world.grid, gens), one)


@settings(max_examples=40, deadline=None)
@given(
    cell=st.integers(0, 10_000),
    noise=st.floats(1e-8, 1.0),
    kind=st.integers(0, 1),
)
def test_a_hypothetical_reading_never_raises_or_negates_a_variance(
    synthetic_world, cell, noise, kind
):
    """0 ≤ v − C²/(s + ν) ≤ v at every cell, for any site and noise."""
    world = synthetic_world
    cfg = MissionConfig(horizon=4, planner="info-gain")
    starts = np.array([[3, 40]])
    _, belief, _ = belief_after_readings(world, cfg, starts)
    f = belief.fields[kind]
    c = np.array([[cell % world.grid.n_cells]])
    C = f.cross_covariance(c)[:, 0]
    after = f.var - C**2 / (f.site_variance(c) + f.site_noise(c) + noise)
    assert (after >= -1e-12).all()
    assert (after <= f.var + 1e-15).all()

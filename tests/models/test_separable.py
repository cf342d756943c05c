"""The lattice-free moments (S > 3) against independent computations: the explicit
lattice tensor, the lattice tables where both exist, Monte Carlo through the exact g,
and a CP decomposition of a tensor of known rank."""

import numpy as np
import pytest

from aslap.config import ScenarioConfig
from aslap.models.propagation import monte_carlo
from aslap.models.separable import SeparableMoments, cp_als, mode_grams
from aslap.world.scenario import build_world


def test_mode_grams_equal_those_of_the_explicit_tensor():
    rng = np.random.default_rng(0)
    bumps = [rng.normal(size=(L, 7)) for L in (5, 6, 4)]
    w = rng.normal(size=7)
    T = np.einsum("i,ai,bi,ci->abc", w, *bumps)
    grams, total = mode_grams(bumps, w)
    for s, G in enumerate(grams):
        unfold = np.moveaxis(T, s, 0).reshape(T.shape[s], -1)
        np.testing.assert_allclose(G, unfold @ unfold.T, rtol=1e-10, atol=1e-10)
    assert total == pytest.approx(float((T**2).sum()), rel=1e-12)


def test_cp_als_recovers_a_tensor_of_known_rank():
    rng = np.random.default_rng(1)
    A = [rng.normal(size=(r, 3)) for r in (6, 5, 4, 3)]
    T = np.einsum("aq,bq,cq,dq->abcd", *A)
    lam, factors, err = cp_als(T, 3, np.random.default_rng(2))
    assert err < 1e-6
    np.testing.assert_allclose(np.einsum("q,aq,bq,cq,dq->abcd", lam, *factors), T, atol=1e-6)


def separable_for(world):
    g = world.latent_map
    S = world.n_sensors
    ls = np.broadcast_to(np.asarray(g.model_.kernel.length_scale, dtype=np.float64), (S,))
    prior_sd = np.sqrt([m.kernel.amplitude for m in world.spatial])
    return SeparableMoments(
        g.X_,
        g.model_.kernel.amplitude * g.alpha_,
        ls,
        g.noise,
        g.low_,
        g.high_,
        prior_sd,
        np.random.default_rng(0),
    ), prior_sd


def test_agrees_with_the_lattice_tables_where_both_exist(synthetic_world):
    w = synthetic_world
    sep, prior_sd = separable_for(w)
    rng = np.random.default_rng(3)
    n = 200
    mu = w.truth[rng.integers(0, len(w.truth), n)].T  # (S, n)
    sd = prior_sd[:, None] * rng.uniform(0.05, 1.0, size=(2, n))
    a, b = sep.evaluate(mu, sd), w.latent_map.expectations_.evaluate(mu, sd)
    assert np.abs(a.mean - b.mean).max() < 3e-3
    np.testing.assert_allclose(a.epistemic, b.epistemic, rtol=0.08, atol=2e-4)
    np.testing.assert_allclose(sep.mean(mu, sd), a.mean, rtol=1e-12, atol=1e-14)


def test_four_observables_against_monte_carlo_through_the_exact_g():
    w = build_world(ScenarioConfig(grid=(10, 12), observables=("z1", "z2", "z3", "z4")))
    g = w.latent_map
    assert g.table_ is None and isinstance(g.expectations_, SeparableMoments)
    prior_sd = np.sqrt([m.kernel.amplitude for m in w.spatial])
    rng = np.random.default_rng(4)
    n, K = 20, 20_000
    mu = w.truth[rng.integers(0, len(w.truth), n)]
    for frac in (0.3, 1.0):
        sd = np.tile(prior_sd * frac, (n, 1))
        ev = g.expectations_.evaluate(mu.T, sd.T)
        mc = monte_carlo(mu, sd**2, g.predict, K, np.random.default_rng(5))
        se = np.sqrt(mc.epistemic / K)
        assert (np.abs(g.model_.mean + ev.mean - mc.mean) <= 5 * se + 3e-3).all()
        np.testing.assert_allclose(ev.epistemic, mc.epistemic, rtol=0.1)
        np.testing.assert_allclose(ev.aleatoric, g.noise)

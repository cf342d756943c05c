"""δ, g's spatial discrepancy: its posterior against a dense solve, the variance fall
against two posteriors, and its hyperparameters recovered from readings and surveys."""

import json

import numpy as np
import pytest
from scipy.optimize import brentq

from aslap.models.discrepancy import (
    DiscrepancyPrior,
    map_discrepancy,
    posterior,
    survey_discrepancy,
    variance_fall,
)

PRIOR = DiscrepancyPrior(0.01, 50.0, 1.5, 0.75, "test")


def rbf(a, b, variance, length_scale):
    """σ² exp(−|a − b|² / 2ℓ²) from explicit differences (not aslap's kernel)."""
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    return variance * np.exp(-0.5 * d2 / length_scale**2)


def gp_draw(rng, xy, variance, length_scale):
    """An exact draw of a zero-mean squared-exponential GP at ``xy``."""
    K = rbf(xy, xy, variance, length_scale)
    K[np.diag_indices_from(K)] += 1e-8 * variance
    return np.linalg.cholesky(K) @ rng.standard_normal(len(xy))


def dense_posterior(variance, length_scale, X, r, noise, cells):
    """δ's posterior at ``cells`` by conditioning the joint Gaussian of (δ(cells), r)
    with numpy.linalg.solve (R&W eq. 2.22–2.24)."""
    P = np.vstack([cells, X])
    joint = rbf(P, P, variance, length_scale)
    n = len(cells)
    joint[n:, n:] += np.diag(noise)
    Scc, Scx, Sxx = joint[:n, :n], joint[:n, n:], joint[n:, n:]
    mean = Scx @ np.linalg.solve(Sxx, r)
    var = np.diag(Scc - Scx @ np.linalg.solve(Sxx, Scx.T))
    return mean, var


def readings(rng, k, side=500.0):
    X = rng.uniform(0.0, side, size=(k, 2))
    return X, rng.normal(0.0, 0.1, k), rng.uniform(1e-3, 5e-3, k)


def test_posterior_matches_dense_solve():
    """The Cholesky posterior equals the joint Gaussian's conditioning to 1e-10."""
    rng = np.random.default_rng(1)
    X, r, noise = readings(rng, 12)
    cells = rng.uniform(0.0, 500.0, size=(60, 2))
    mean, var = posterior(0.02, 90.0, X, r, noise, cells)
    want_mean, want_var = dense_posterior(0.02, 90.0, X, r, noise, cells)
    np.testing.assert_allclose(mean, want_mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(var, want_var, rtol=0, atol=1e-10)
    assert ((var >= 0) & (var <= 0.02)).all()
    assert var.min() < 0.5 * 0.02  # the readings do inform some cells


def test_posterior_without_readings_is_the_prior():
    """k = 0: mean 0 and variance σ_δ² at every cell."""
    cells = np.random.default_rng(2).uniform(0.0, 100.0, size=(5, 2))
    mean, var = posterior(0.03, 40.0, np.empty((0, 2)), np.empty(0), np.empty(0), cells)
    np.testing.assert_allclose(mean, 0.0, rtol=0, atol=0)
    np.testing.assert_allclose(var, 0.03, rtol=0, atol=0)


def test_variance_fall_is_the_drop_of_the_summed_posterior_variance():
    """Each candidate's value equals Σ var before − Σ var after adding its reading."""
    rng = np.random.default_rng(3)
    X, _, noise = readings(rng, 10)
    cells = rng.uniform(0.0, 500.0, size=(80, 2))
    candidates = np.array([0, 5, 17, 33, 34, 79])
    nu = rng.uniform(1e-3, 1e-2, len(candidates))
    got = variance_fall(0.02, 90.0, X, noise, cells, candidates, nu)
    before = posterior(0.02, 90.0, X, np.zeros(len(X)), noise, cells)[1].sum()
    for value, c, v in zip(got, candidates, nu, strict=True):
        X1 = np.vstack([X, cells[c]])
        after = posterior(0.02, 90.0, X1, np.zeros(len(X1)), np.append(noise, v), cells)[1]
        assert value == pytest.approx(before - after.sum(), rel=0, abs=1e-10)


def test_variance_fall_of_one_cell_without_readings_is_the_closed_form():
    """One cell, no readings: the drop is σ² − σ²ν/(σ² + ν) = σ⁴/(σ² + ν)."""
    got = variance_fall(0.04, 30.0, np.empty((0, 2)), np.empty(0), np.zeros((1, 2)), [0], [0.01])
    assert got[0] == pytest.approx(0.04**2 / (0.04 + 0.01), rel=1e-14)


def test_map_without_readings_is_the_prior_median():
    """k = 0: the prior's centre."""
    got = map_discrepancy(PRIOR, np.empty((0, 2)), np.empty(0), np.empty(0))
    assert got == (PRIOR.variance, PRIOR.length_scale)


@pytest.mark.parametrize("seed", range(5))
def test_forty_readings_overrule_the_prior(seed):
    """40 readings of a GP with 20× the prior's variance and 3× its length scale give
    both back within a factor 2."""
    rng = np.random.default_rng(seed)
    variance, length_scale, nu = 20 * PRIOR.variance, 3 * PRIOR.length_scale, 2e-3
    X = rng.uniform(0.0, 1500.0, size=(40, 2))
    K = rbf(X, X, variance, length_scale) + nu * np.eye(40)
    r = np.linalg.cholesky(K) @ rng.standard_normal(40)
    v, ls = map_discrepancy(PRIOR, X, r, np.full(40, nu))
    assert 0.5 < v / variance < 2.0
    assert 0.5 < ls / length_scale < 2.0


def test_two_readings_do_not_overrule_the_prior():
    """Two readings 10 km apart (uncorrelated for every ℓ searched): ℓ stays at the
    prior's median, and σ² is the root of the 1-D stationarity condition, between the
    prior's median and the readings' own maximum-likelihood value."""
    X = np.array([[0.0, 0.0], [10_000.0, 0.0]])
    r = np.array([0.45, -0.40])
    nu = np.full(2, 1e-3)
    v, ls = map_discrepancy(PRIOR, X, r, nu)
    assert ls == pytest.approx(PRIOR.length_scale, rel=1e-6)

    u0, s = np.log(PRIOR.variance), PRIOR.variance_log_sd

    def slope(u):  # d/du of Σ log N(r_i | 0, e^u + ν) − (u − u0)² / 2s²
        c = np.exp(u) + nu
        return 0.5 * (np.exp(u) * (r**2 / c**2 - 1.0 / c)).sum() - (u - u0) / s**2

    u = brentq(slope, u0, u0 + 3 * s, xtol=1e-14)
    assert v == pytest.approx(np.exp(u), rel=1e-6)
    # Two readings weigh about twice the prior: σ² goes ~2/3 of the way (in log) to
    # their maximum-likelihood value, not all of it.
    ml = np.log((r**2 - nu).mean())
    assert 0.4 < (np.log(v) - u0) / (ml - u0) < 0.85


def synthetic_survey(seed, spatial_error, m=3000):
    """A survey over 1800 m × 900 m: two smooth observables, the latent a known
    function of them plus white noise of sd 0.03 and, if ``spatial_error``, a spatial
    GP of variance 0.01 and length scale 150 m."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform([0.0, 0.0], [1800.0, 900.0], size=(m, 2))
    Z = np.stack([_smooth(rng, xy) for _ in range(2)], axis=1)
    Z = (Z - Z.min(axis=0)) / np.ptp(Z, axis=0)
    phi = 0.2 + 0.4 * Z[:, 0] + 0.15 * np.sin(4.0 * Z[:, 1]) + 0.03 * rng.standard_normal(m)
    if spatial_error:
        phi += gp_draw(rng, xy, 0.01, 150.0)
    return xy, Z, phi


def _smooth(rng, xy, length_scale=80.0, features=500):
    """A unit-variance squared-exponential GP sample by random Fourier features."""
    w = rng.normal(0.0, 1.0 / length_scale, size=(features, 2))
    b = rng.uniform(0.0, 2.0 * np.pi, features)
    return np.sqrt(2.0 / features) * np.cos(xy @ w.T + b).sum(axis=1)


def test_survey_recovers_a_known_discrepancy():
    """g's held-out residuals give δ's variance and length scale within a factor 2.5."""
    xy, Z, phi = synthetic_survey(0, spatial_error=True)
    prior = survey_discrepancy(xy, Z, phi, np.random.default_rng(100))
    assert 0.01 / 2.5 < prior.variance < 0.01 * 2.5
    assert 150.0 / 2.5 < prior.length_scale < 150.0 * 2.5
    assert (prior.variance_log_sd, prior.length_log_sd) == (1.5, 0.75)


def test_survey_without_spatial_error_gives_a_small_variance():
    """φ = g-exact function of Z + white noise: σ_δ² ≤ 0.2 × the noise variance."""
    xy, Z, phi = synthetic_survey(0, spatial_error=False)
    prior = survey_discrepancy(xy, Z, phi, np.random.default_rng(100))
    assert prior.variance <= 0.2 * 0.03**2


def test_prior_json_round_trip_is_exact():
    """to_dict → JSON → from_dict gives the same prior, float for float."""
    prior = DiscrepancyPrior(0.1 + 0.2, 123.456789012345, 1.5, 0.75, "survey: ø")
    back = DiscrepancyPrior.from_dict(json.loads(json.dumps(prior.to_dict())))
    assert back == prior


def test_bad_shapes_and_values_are_refused():
    """Wrong shapes and non-positive noise raise ValueError naming what was expected."""
    X = np.zeros((3, 2))
    with pytest.raises(ValueError, match="r \\(k,\\)"):
        posterior(0.01, 50.0, X, np.zeros(2), np.ones(3), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="positive"):
        map_discrepancy(PRIOR, X, np.zeros(3), np.array([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="cells"):
        variance_fall(0.01, 50.0, X, np.ones(3), np.zeros((4, 2)), [4], [1.0])
    with pytest.raises(ValueError, match="length_scale"):
        DiscrepancyPrior(0.01, -1.0, 1.5, 0.75, "bad")

"""Joint draws of φ for one mission and the max/min summary: the field's covariance
against the dense posterior (R&W eq. 2.24), the draws' moments against φ̂ as mapped and
their covariance against the field's, one seed one set of draws, and the summary on
hand-made draws (closed forms and brute force)."""

from itertools import combinations

import numpy as np
import pytest

from aslap.belief import DEFAULT_RULE, FormRule, Team, TeamBelief
from aslap.belief.extreme import (
    credible_cells,
    entropy,
    extreme_distribution,
    extreme_summary,
    field_covariance,
    gaussian_draws,
    sample_fields,
    sample_latent,
)
from aslap.belief.fields import make_form
from aslap.config import MissionConfig
from aslap.errors import NumericalError


def observed_belief(world, rule=DEFAULT_RULE, steps=5, seed=0, **kw):
    """A one-mission belief after a first reading and ``steps`` readings of both robots
    at random cells, each the truth there."""
    cfg = MissionConfig(horizon=10, **kw)
    b = TeamBelief(world, Team.of(world, 1), cfg, 1, rule=rule)
    rng = np.random.default_rng(seed)
    robots = np.array([0, 1])
    for t in range(steps + 1):
        cells = rng.integers(0, world.grid.n_cells, (1, 2))
        b.observe(robots, cells, world.truth[cells[0], robots][None], first=t == 0)
    return b


def dense_covariance(kernel, X, noise, Xs):
    """R&W eq. 2.24: K** − K*X (K_XX + diag noise)⁻¹ KX*."""
    A = kernel(X, X) + np.diag(noise)
    Ks = kernel(X, Xs)
    return kernel(Xs, Xs) - Ks.T @ np.linalg.solve(A, Ks)


@pytest.mark.parametrize("ratio", [2.0, 0.0], ids=["whitened", "covariance"])
def test_field_covariance_is_the_dense_posterior(synthetic_world, ratio):
    """Without h_s every observation is a plain reading: each exact form's covariance
    over the cells is the dense GP posterior's of its record of readings."""
    w = synthetic_world
    b = observed_belief(w, FormRule(covariance_ratio=ratio), correlation=False)
    for t, f in enumerate(b.fields):
        X, _, noise = f.observations(0)
        want = dense_covariance(w.spatial[t].kernel, X, noise, w.grid.centres)
        got = field_covariance(f, 0)
        np.testing.assert_allclose(got, want, atol=1e-9 * want.diagonal().max())
        np.testing.assert_allclose(got, got.T, rtol=0, atol=0)


def test_sparse_form_covariance_keeps_each_cells_variance(synthetic_world):
    """The sparse form's covariance through its inducing cells lacks the FITC residual;
    field_covariance puts it back on the diagonal, which is then the field's var."""
    w = synthetic_world
    f = make_form(w, 0, 1, 8, (), "sparse")
    f.add(np.array([[3, 40, 90]]), np.array([[0.2, 0.5, 0.7]]), np.full((1, 3), 0.01))
    cov = field_covariance(f, 0)
    np.testing.assert_allclose(np.diag(cov), f.var[0], rtol=1e-12)
    assert np.linalg.eigvalsh(cov).min() > -1e-10 * f.var.max()


@pytest.mark.parametrize("discrepancy", ["off", "survey"])
def test_draws_match_phi_hat_as_mapped(synthetic_world, discrepancy):
    """Every cell's mean and variance of the draws is φ̂'s (mapped) within 5 standard
    errors (the variance's from the draws' own fourth moment), with and without δ
    (with δ, after two latent readings)."""
    w = synthetic_world
    b = observed_belief(w, discrepancy=discrepancy)
    if discrepancy == "survey":
        b.observe_latent(np.array([0, 0]), np.array([20, 80]), w.latent_truth[[20, 80]])
    now = b.mapped()
    D = 6000
    s = sample_latent(b, 0, D, np.random.default_rng(1))
    assert s.shape == (D, w.grid.n_cells) and s.dtype == np.float64
    mean_se = np.sqrt(now.var[0] / D)
    assert np.abs(s.mean(axis=0) - now.mean[0]).max() < 5 * mean_se.max()
    assert (np.abs(s.mean(axis=0) - now.mean[0]) < 5 * mean_se).all()
    dev = s - s.mean(axis=0)
    var = (dev**2).mean(axis=0)
    var_se = np.sqrt(((dev**4).mean(axis=0) - var**2) / D)
    assert (np.abs(var - now.var[0]) < 5 * var_se).all()
    # The field without g's white noise: the same mean, the variance less g's noise
    # (where the cell's variance holds that much beyond δ's and Ẑ's parts).
    f = sample_latent(b, 0, D, np.random.default_rng(1), white=False)
    assert (np.abs(f.mean(axis=0) - now.mean[0]) < 5 * mean_se).all()
    fvar = f.var(axis=0)
    fdev = f - f.mean(axis=0)
    fvar_se = np.sqrt(((fdev**4).mean(axis=0) - fvar**2) / D)
    assert (fvar < var).all()
    if discrepancy == "off":  # with δ the white part outside δ is smaller than g's noise
        assert (np.abs(fvar - (now.var[0] - w.latent_map.noise)) < 5 * fvar_se).all()


def test_draws_of_the_fields_are_joint(synthetic_world):
    """The fields' draws have each field's posterior covariance between cells (within
    5 standard errors of a sample covariance), not only its variances: neighbouring
    cells move together."""
    w = synthetic_world
    b = observed_belief(w)
    D = 6000
    z = sample_fields(b, 0, D, np.random.default_rng(2))
    cells = np.array([10, 11, 25, 60, 120])
    for t, f in enumerate(b.fields):
        cov = field_covariance(f, 0)[np.ix_(cells, cells)]
        emp = np.cov(z[:, t, cells].T)
        v = np.diag(cov)
        se = np.sqrt((np.outer(v, v) + cov**2) / D)
        assert (np.abs(emp - cov) < 5 * se).all()
        assert emp[0, 1] > 0.5 * np.sqrt(emp[0, 0] * emp[1, 1])  # neighbours: correlated


def test_same_seed_same_draws_and_the_belief_untouched(synthetic_world):
    """One seed gives the same draws bit for bit, another seed others; sampling leaves
    the belief as it was."""
    w = synthetic_world
    b = observed_belief(w)
    before = b.mapped().mean.copy(), b.zvar().copy()
    a = sample_latent(b, 0, 50, np.random.default_rng(7))
    again = sample_latent(b, 0, 50, np.random.default_rng(7))
    other = sample_latent(b, 0, 50, np.random.default_rng(8))
    np.testing.assert_array_equal(a, again)
    assert not np.allclose(a, other)
    np.testing.assert_array_equal(b.mapped().mean, before[0])
    np.testing.assert_array_equal(b.zvar(), before[1])


def test_bad_arguments_are_refused(synthetic_world):
    b = observed_belief(synthetic_world, steps=0)
    with pytest.raises(ValueError, match="mission b"):
        sample_latent(b, 1, 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match="draws"):
        sample_latent(b, 0, 0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="samples must have shape"):
        extreme_summary(synthetic_world, np.zeros((3, 4)), True)


def test_gaussian_draws_jitter_then_fail():
    """A rank-one covariance draws along its one direction (jitter at most 1e-6 of its
    variance); an indefinite one is a NumericalError naming it."""
    u = np.array([1.0, 2.0, -1.0])
    x = gaussian_draws(np.outer(u, u), 2000, np.random.default_rng(0), "rank one")
    resid = x - np.outer(x @ u / (u @ u), u)
    assert np.abs(resid).max() < 1e-2
    np.testing.assert_allclose(x.var(axis=0), u * u, rtol=0.1)
    with pytest.raises(NumericalError, match="indefinite one"):
        gaussian_draws(np.diag([2.0, -1.0]), 5, np.random.default_rng(0), "indefinite one")


# ---------------------------------------------------------------------- the summary
def hand_draws(n=12):
    """10 draws over ``n`` cells whose maxima lie at cells 0,0,0,0,1,1,1,2,2,3 (and
    minima at 11 − those), the maxima's values 1.0 … 1.9."""
    where = np.array([0, 0, 0, 0, 1, 1, 1, 2, 2, 3])
    s = np.zeros((10, n))
    s[np.arange(10), where] = 1.0 + 0.1 * np.arange(10)
    s[np.arange(10), n - 1 - where] = -1.0 - 0.1 * np.arange(10)
    return s, where


def test_extreme_distribution_counts_the_draws_argmax():
    s, _ = hand_draws()
    np.testing.assert_allclose(extreme_distribution(s, True)[:5], [0.4, 0.3, 0.2, 0.1, 0.0])
    np.testing.assert_allclose(extreme_distribution(s, False)[::-1][:4], [0.4, 0.3, 0.2, 0.1])


def test_entropy_closed_forms():
    """log n nats for a uniform distribution over n cells, 0 for a certain one, and
    −Σ p log p for the hand-made one."""
    assert entropy(np.full(455, 1 / 455)) == pytest.approx(np.log(455), rel=1e-12)
    assert entropy(np.eye(5)[2]) == 0.0
    p = np.array([0.4, 0.3, 0.2, 0.1])
    assert entropy(p) == pytest.approx(-(p * np.log(p)).sum(), rel=1e-12)


@pytest.mark.parametrize(("mass", "size"), [(0.9, 3), (0.95, 4), (0.5, 2), (0.4, 1), (1.0, 4)])
def test_credible_region_is_the_smallest_with_the_mass(mass, size):
    """The region holds at least the mass, and no set of fewer cells does (every subset
    of one fewer cell checked)."""
    p = np.array([0.1, 0.0, 0.3, 0.4, 0.0, 0.2])
    region = credible_cells(p, mass)
    assert len(region) == size
    assert p[region].sum() >= mass - 1e-12
    for smaller in combinations(range(len(p)), size - 1):
        assert p[list(smaller)].sum() < mass - 1e-12
    assert list(region) == list(np.argsort(-p, kind="stable")[:size])  # most probable first


def test_summary_of_hand_made_draws(synthetic_world):
    """Mode, region, entropy and the value's quantiles in physical units, by hand."""
    w = synthetic_world
    n = w.grid.n_cells
    s, _ = hand_draws(n)
    out = extreme_summary(w, s, upper=True)
    assert out["mode_cell"] == 0 and out["mode_probability"] == pytest.approx(0.4)
    assert list(out["region"]) == [0, 1, 2] and out["region_mass"] == pytest.approx(0.9)
    assert out["entropy"] == pytest.approx(entropy(np.array([0.4, 0.3, 0.2, 0.1])))
    dx, dy = w.grid.cell
    assert out["region_area_m2"] == pytest.approx(3 * dx * dy)
    maxima = 1.0 + 0.1 * np.arange(10)
    q = w.scalers[w.latent].inverse(np.quantile(maxima, [0.05, 0.5, 0.95]))
    assert (out["value_low"], out["value_median"], out["value_high"]) == pytest.approx(tuple(q))
    assert out["value_low"] < out["value_median"] < out["value_high"]
    # The mean's extreme: the draws' by default, φ̂'s when given.
    assert out["mean_cell"] == int(np.argmax(s.mean(axis=0)))
    mean = np.zeros(n)
    mean[7] = 1.0
    assert extreme_summary(w, s, True, mean=mean)["mean_cell"] == 7
    assert out["mode_xy"] == pytest.approx(tuple(w.grid.centres[0]))


def test_argmin_is_the_argmax_of_the_negated_draws(synthetic_world):
    """min of the draws and max of their negatives: the same distribution, cells and
    entropy; the values are those of the minima."""
    w = synthetic_world
    b = observed_belief(w)
    s = sample_latent(b, 0, 400, np.random.default_rng(3))
    lo, hi = extreme_summary(w, s, upper=False), extreme_summary(w, -s, upper=True)
    np.testing.assert_array_equal(lo["probability"], hi["probability"])
    np.testing.assert_array_equal(lo["region"], hi["region"])
    for key in ("mode_cell", "mean_cell", "entropy", "region_mass"):
        assert lo[key] == hi[key]
    q = w.scalers[w.latent].inverse(np.quantile(s.min(axis=1), [0.05, 0.5, 0.95]))
    assert (lo["value_low"], lo["value_median"], lo["value_high"]) == pytest.approx(tuple(q))
    assert lo["probability"].sum() == pytest.approx(1.0)
    assert lo["region_mass"] >= 0.9

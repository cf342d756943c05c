import numpy as np
import pytest

from aslap.models.latent_map import LatentMap
from aslap.models.propagation import gauss_hermite, monte_carlo


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(0)
    Z = rng.uniform(0, 1, size=(1500, 2))
    f = 0.5 * np.sin(3 * Z[:, 0]) + 0.4 * Z[:, 1] ** 2
    phi = f + rng.normal(0, 0.05, size=len(Z))
    return LatentMap(max_points=400).fit(Z, phi, np.random.default_rng(1))


def test_recovers_known_relation_and_aleatoric_noise(fitted):
    rng = np.random.default_rng(2)
    Z = rng.uniform(0.1, 0.9, size=(500, 2))
    m, v = fitted.predict(Z)
    truth = 0.5 * np.sin(3 * Z[:, 0]) + 0.4 * Z[:, 1] ** 2
    assert np.sqrt(np.mean((m - truth) ** 2)) < 0.015
    assert fitted.noise == pytest.approx(0.05**2, rel=0.25)
    # Inside the data, g's variance is the aleatoric noise plus a little model variance.
    assert np.all(v >= fitted.noise) and np.median(v) < 1.5 * fitted.noise
    # Far outside the data g reverts to its prior: much more variance.
    _, v_far = fitted.predict(np.array([[3.0, 3.0]]))
    assert v_far[0] > 5 * fitted.noise


def test_lattice_agrees_with_exact_prediction(fitted):
    rng = np.random.default_rng(3)
    Z = rng.uniform(-0.4, 1.4, size=(2000, 2))
    m, v = fitted.predict(Z)
    mf, vf = fitted.predict_fast(Z)
    assert np.max(np.abs(mf - m)) < 2e-3
    assert np.max(np.abs(vf - v)) < 2e-4


def test_latent_belief_mc_and_quadrature_agree_through_g(fitted):
    rng = np.random.default_rng(4)
    mu = rng.uniform(0.2, 0.8, size=(30, 2))
    var = rng.uniform(1e-3, 2e-2, size=(30, 2))
    quad = gauss_hermite(mu, var, fitted.predict, points=7)
    K = 3000
    mc = monte_carlo(mu, var, fitted.predict, K, np.random.default_rng(5))
    se = np.sqrt(quad.epistemic / K)
    assert (np.abs(mc.mean - quad.mean) <= 4 * se + 1e-9).all()
    np.testing.assert_allclose(mc.var, quad.var, rtol=0.15)


def test_input_dimension_is_checked(fitted):
    with pytest.raises(ValueError, match=r"shape \(k, 2\)"):
        fitted.predict(np.zeros((4, 3)))


@pytest.mark.parametrize("S", [1, 2, 3])
def test_lattice_matches_scipy_and_is_exact_for_multilinear_functions(S):
    from scipy.interpolate import RegularGridInterpolator

    from aslap.models.lattice import Lattice

    rng = np.random.default_rng(S)
    size = 7
    axes = [np.linspace(-1, 2, size)] * S
    values = rng.normal(size=(size,) * S + (2,))
    lattice = Lattice(values, np.full(S, -1.0), np.full(S, 2.0))
    Z = rng.uniform(-1, 2, size=(300, S))
    ref = RegularGridInterpolator(axes, values)(Z)
    np.testing.assert_allclose(lattice(Z).T, ref, atol=1e-12)
    # A product of affine functions is reproduced exactly, even between nodes.
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    f = lambda x: np.prod(1.0 + 0.5 * x, axis=-1)  # noqa: E731
    exact = Lattice(f(mesh)[..., None], np.full(S, -1.0), np.full(S, 2.0))
    np.testing.assert_allclose(exact(Z)[0], f(Z), atol=1e-12)
    # Inputs beyond the lattice are clamped to its edge.
    edge = exact(np.full((1, S), 5.0))[0, 0]
    np.testing.assert_allclose(edge, np.prod(1.0 + 0.5 * np.full(S, 2.0)), atol=1e-12)


@pytest.mark.parametrize("ratio", [0.05, 0.4, 0.8, 1.5, 3.0])
def test_deterministic_moments_agree_with_monte_carlo_at_any_spread(fitted, ratio):
    """Ẑ's standard deviation from a twentieth of g's length scale to three times it
    (a field at its prior), including cells where only one field is uncertain."""
    rng = np.random.default_rng(int(ratio * 100))
    ls = np.asarray(fitted.model_.kernel.length_scale)
    mu = rng.uniform(0.2, 0.8, size=(24, 2))
    var = np.tile((ratio * ls) ** 2, (24, 1))
    var[:8, 1] = (0.05 * ls[1]) ** 2  # mixed: the second field well measured
    K = 100_000
    mc = monte_carlo(mu, var, fitted.predict_fast, K, np.random.default_rng(6))
    out = fitted.moments(mu, var)
    se = np.sqrt(mc.epistemic / K)
    assert (np.abs(out.mean - mc.mean) <= 5 * se + 2e-4).all()
    np.testing.assert_allclose(out.var, mc.var, rtol=0.03)
    np.testing.assert_allclose(out.epistemic, mc.epistemic, rtol=0.1, atol=2e-5)


def test_lazy_latent_at_cells_matches_every_cell(fitted):
    """TabulatedLatent: variances at a few cells (the planner's candidates) equal the same
    cells of the full computation, before and after the mean was located."""
    rng = np.random.default_rng(11)
    mu = rng.uniform(0, 1, size=(300, 2))
    var = rng.uniform(0, 0.05, size=(300, 2))
    cells = np.array([3, 7, 7, 250, 0])
    first = fitted.moments(mu, var).at(cells)  # nothing located yet
    full = fitted.moments(mu, var)
    _ = full.mean  # locates every cell
    later = full.at(cells)
    for part in ("mean", "var", "epistemic"):
        np.testing.assert_allclose(getattr(first, part), getattr(full, part)[cells], atol=1e-14)
        np.testing.assert_allclose(getattr(later, part), getattr(full, part)[cells], atol=1e-14)
    assert (full.var >= fitted.noise + full.epistemic - 1e-15).all()

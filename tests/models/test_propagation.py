import numpy as np
import pytest

from aslap.models.propagation import gauss_hermite, monte_carlo, quadrature_rule


def linear_g(a, b, noise):
    def predict(z):
        return z @ a + b, np.full(len(z), noise)

    return predict


@pytest.fixture
def belief():
    rng = np.random.default_rng(1)
    return rng.uniform(0, 1, size=(40, 3)), rng.uniform(0.001, 0.05, size=(40, 3))


def test_quadrature_weights_integrate_moments():
    nodes, w = quadrature_rule(2, 5)
    assert w.sum() == pytest.approx(1.0, abs=1e-14)
    assert (w * nodes[:, 0] ** 2).sum() == pytest.approx(1.0, abs=1e-12)
    assert (w * nodes[:, 0] ** 4).sum() == pytest.approx(3.0, abs=1e-12)


def test_linear_map_closed_form(belief):
    """g(z) = a·z + b with noise v: mean a·μ + b, variance v + Σ a_s² σ_s²."""
    mu, var = belief
    a, b, v = np.array([0.5, -1.2, 2.0]), 0.3, 0.01
    out = gauss_hermite(mu, var, linear_g(a, b, v), points=3)
    np.testing.assert_allclose(out.mean, mu @ a + b, atol=1e-12)
    np.testing.assert_allclose(out.epistemic, var @ a**2, atol=1e-12)
    np.testing.assert_allclose(out.var, v + var @ a**2, atol=1e-12)


def test_quadratic_map_closed_form():
    """g(z) = z²: E = μ² + σ², Var = 4μ²σ² + 2σ⁴ (exact for q ≥ 3)."""
    mu, var = np.array([[0.3], [-1.0], [2.0]]), np.array([[0.04], [0.5], [1.0]])
    out = gauss_hermite(mu, var, lambda z: (z[:, 0] ** 2, np.zeros(len(z))), points=3)
    np.testing.assert_allclose(out.mean, (mu**2 + var)[:, 0], atol=1e-12)
    np.testing.assert_allclose(out.var, (4 * mu**2 * var + 2 * var**2)[:, 0], atol=1e-12)


def test_monte_carlo_agrees_with_quadrature_within_its_error(belief):
    """A nonlinear g: MC mean within 4 standard errors of the quadrature value."""
    mu, var = belief

    def g(z):
        return np.sin(3 * z[:, 0]) * z[:, 1] + z[:, 2] ** 2, 0.002 + 0.01 * z[:, 0] ** 2

    quad = gauss_hermite(mu, var, g, points=8)
    K = 4000
    mc = monte_carlo(mu, var, g, K, np.random.default_rng(7))
    se = np.sqrt(quad.epistemic / K)
    assert (np.abs(mc.mean - quad.mean) <= 4 * se + 1e-12).all()
    # Sample variance: relative standard error ≈ sqrt(2/K) for near-Gaussian output.
    np.testing.assert_allclose(mc.epistemic, quad.epistemic, rtol=6 * np.sqrt(2 / K), atol=1e-7)


def test_zero_variance_collapses_to_g(belief):
    mu, _ = belief
    a = np.array([1.0, 2.0, 3.0])
    out = gauss_hermite(mu, np.zeros_like(mu), linear_g(a, 0.0, 0.02))
    np.testing.assert_allclose(out.mean, mu @ a, atol=1e-12)
    np.testing.assert_allclose(out.var, 0.02, atol=1e-12)
    assert np.all(out.epistemic < 1e-15)


def test_shape_mismatch_is_rejected():
    with pytest.raises(ValueError, match=r"shape \(n, S\)"):
        gauss_hermite(np.zeros((3, 2)), np.zeros((3, 1)), linear_g(np.ones(2), 0, 0))


def test_hat_expectations_are_exact_for_linear_interpolants():
    from aslap.models.propagation import hat_expectations

    nodes = np.linspace(-2.0, 5.0, 141)
    mu = np.array([0.3, 0.5, 1.1])
    sd = np.array([0.01, 0.2, 0.4])  # supports well inside the lattice
    U = hat_expectations(mu, sd, nodes)
    np.testing.assert_allclose(U.sum(axis=1), 1.0, atol=1e-12)
    # The interpolant of an affine function is itself: E = a·μ + b.
    np.testing.assert_allclose(U @ (2.0 * nodes - 1.0), 2.0 * mu - 1.0, rtol=0, atol=1e-10)
    # A kinked function: E[|Z - 0.5|] for Z ~ N(μ, σ²) in closed form (node on the kink).
    from scipy.stats import norm

    d = (mu - 0.5) / sd
    folded = sd * np.sqrt(2 / np.pi) * np.exp(-(d**2) / 2) + (mu - 0.5) * (1 - 2 * norm.cdf(-d))
    np.testing.assert_allclose(U @ np.abs(nodes - 0.5), folded, rtol=0, atol=1e-10)


def test_clamped_ends_hold_the_edge_value():
    from aslap.models.propagation import hat_expectations

    nodes = np.linspace(0.0, 1.0, 11)
    U = hat_expectations(np.array([-5.0, 6.0]), np.array([0.3, 0.3]), nodes)
    np.testing.assert_allclose(U[0, 0], 1.0, atol=1e-12)
    np.testing.assert_allclose(U[1, -1], 1.0, atol=1e-12)

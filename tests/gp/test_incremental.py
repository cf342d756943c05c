import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aslap.errors import NumericalError
from aslap.gp.incremental import IncrementalGP
from aslap.gp.kernels import RBF


def dense_posterior(kernel, X, y, noise, Xs, mu0):
    """Direct solve of R&W Eq. 2.22–2.24 with heteroscedastic noise (independent oracle)."""
    K = kernel(X, X) + np.diag(noise)
    Ks = kernel(X, Xs)
    mean = mu0 + Ks.T @ np.linalg.solve(K, y - mu0)
    cov = kernel(Xs, Xs) - Ks.T @ np.linalg.solve(K, Ks)
    return mean, np.diag(cov)


def test_rbf_closed_form():
    k = RBF(2.0, 3.0)
    a, b = np.array([[0.0, 0.0]]), np.array([[3.0, 4.0]])
    assert k(a, b)[0, 0] == pytest.approx(2.0 * np.exp(-25.0 / 18.0), rel=1e-14)
    ard = RBF(1.0, (1.0, 2.0))
    assert ard(a, b)[0, 0] == pytest.approx(np.exp(-0.5 * (9.0 + 4.0)), rel=1e-14)


def test_incremental_matches_dense_solve():
    rng = np.random.default_rng(0)
    kernel = RBF(0.7, 1.3)
    Xs = rng.uniform(0, 5, size=(60, 2))
    X = rng.uniform(0, 5, size=(150, 2))  # exceeds the initial capacity: growth path
    y = rng.normal(size=150)
    noise = rng.uniform(1e-4, 0.3, size=150)  # heteroscedastic, as for pseudo-observations
    gp = IncrementalGP(kernel, Xs, prior_mean=0.4, capacity=8)
    for i in range(150):
        gp.add(X[i], y[i], noise[i])
        if i in (0, 7, 8, 63, 149):
            mean, var = dense_posterior(kernel, X[: i + 1], y[: i + 1], noise[: i + 1], Xs, 0.4)
            np.testing.assert_allclose(gp.mean, mean, atol=1e-9, rtol=0)
            np.testing.assert_allclose(gp.var, var, atol=1e-9, rtol=0)


def test_noise_free_observation_leaves_no_variance():
    kernel = RBF(1.0, 2.0)
    Xs = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 10.0]])
    gp = IncrementalGP(kernel, Xs)
    gp.add(Xs[0], 3.0, 0.0)
    assert gp.var[0] == pytest.approx(0.0, abs=1e-8)
    assert gp.mean[0] == pytest.approx(3.0, abs=1e-8)
    # Closed form one cell away: σ² = 1 - k², μ = k·3 with k = exp(-1/8).
    k = np.exp(-1 / 8)
    assert gp.var[1] == pytest.approx(1 - k**2, rel=1e-10)
    assert gp.mean[1] == pytest.approx(3 * k, rel=1e-10)
    assert gp.var[2] == pytest.approx(1.0, rel=1e-10)


def test_duplicate_noise_free_observation_is_absorbed_by_jitter():
    gp = IncrementalGP(RBF(1.0, 1.0), np.zeros((1, 2)))
    gp.add(np.zeros(2), 1.0, 0.0)
    gp.add(np.zeros(2), 1.0, 0.0)  # singular without jitter
    assert gp.mean[0] == pytest.approx(1.0, abs=1e-6)
    assert np.isfinite(gp.var).all()


def test_condition_returns_new_belief_and_leaves_original():
    gp = IncrementalGP(RBF(1.0, 1.0), np.array([[0.0, 0.0], [2.0, 0.0]]))
    before = gp.mean.copy(), gp.var.copy()
    new = gp.condition(np.array([0.0, 0.0]), 2.0, 0.01)
    np.testing.assert_array_equal(gp.mean, before[0])
    np.testing.assert_array_equal(gp.var, before[1])
    assert gp.n_observations == 0 and new.n_observations == 1
    assert new.var[0] < before[1][0]


@settings(max_examples=40, deadline=None)
@given(
    pts=st.lists(st.tuples(st.integers(0, 4), st.integers(0, 4)), min_size=1, max_size=25),
    noise=st.floats(0.0, 0.5),
)
def test_posterior_variance_between_zero_and_prior(pts, noise):
    """Random observation sets on a coarse lattice, so duplicates are common."""
    kernel = RBF(1.5, 1.0)
    Xs = np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0)), -1).reshape(-1, 2)
    gp = IncrementalGP(kernel, Xs, capacity=4)
    rng = np.random.default_rng(len(pts))
    for p in pts:
        gp.add(np.array(p, dtype=float), float(rng.normal()), noise)
    assert (gp.var >= 0).all()
    assert (gp.var <= 1.5 + 1e-12).all()
    if noise > 1e-3:  # well conditioned: the incremental factor reproduces the dense one
        X, y, nz = gp.observations
        mean, var = dense_posterior(kernel, X, y, nz, Xs, 0.0)
        np.testing.assert_allclose(gp.mean, mean, atol=1e-8)
        np.testing.assert_allclose(gp.var, var, atol=1e-8)


def test_kernel_is_exact_far_from_the_origin():
    """UTM coordinates (~5e6 m) must not lose the metre-scale distances to round-off."""
    k = RBF(1.0, 10.0)
    a = np.array([[644200.0, 5045000.0]])
    b = a + np.array([[0.0, 1e-3], [3.0, 4.0]])
    np.testing.assert_allclose(
        k(a, b)[0], np.exp(-0.5 * np.array([1e-6, 25.0]) / 100.0), rtol=1e-13
    )


def test_add_at_prediction_points_matches_dense_solve_and_add():
    """The solve-free update at a prediction point, mixed with general updates, is the
    same exact posterior."""
    rng = np.random.default_rng(4)
    kernel = RBF(0.5, 2.0)
    Xs = rng.uniform(0, 10, size=(80, 2))
    gp = IncrementalGP(kernel, Xs, prior_mean=-0.2, capacity=4)
    X, y, nz = [], [], []
    for i in range(200):
        noise = float(rng.uniform(1e-4, 0.1))
        value = float(rng.normal())
        if i % 3:
            j = int(rng.integers(80))  # revisits are frequent: 200 draws over 80 points
            gp.add_at(j, value, noise)
            X.append(Xs[j])
        else:
            x = rng.uniform(0, 10, size=2)
            gp.add(x, value, noise)
            X.append(x)
        y.append(value)
        nz.append(noise)
    mean, var = dense_posterior(kernel, np.array(X), np.array(y), np.array(nz), Xs, -0.2)
    np.testing.assert_allclose(gp.mean, mean, atol=1e-9, rtol=0)
    np.testing.assert_allclose(gp.var, var, atol=1e-9, rtol=0)


def test_add_at_noise_free_duplicate_uses_jitter():
    gp = IncrementalGP(RBF(1.0, 1.0), np.array([[0.0, 0.0], [1.0, 1.0]]))
    gp.add_at(0, 2.0, 0.0)
    gp.add_at(0, 2.0, 0.0)
    assert gp.mean[0] == pytest.approx(2.0, abs=1e-6)
    assert gp.var[0] == pytest.approx(0.0, abs=1e-8)


@pytest.mark.parametrize("k", [2, 3, 12])  # hand-factorised blocks and the LAPACK path
def test_block_update_matches_dense_solve_and_one_by_one(k):
    """add_many_at: the same posterior as a direct solve and as k single updates,
    including repeated cells in one block (two robots in the same cell)."""
    rng = np.random.default_rng(k)
    kernel = RBF(0.5, 0.8)
    pts = rng.uniform(0, 4, size=(50, 2))
    block = IncrementalGP(kernel, pts, prior_mean=0.2)
    single = IncrementalGP(kernel, pts, prior_mean=0.2)
    cells, ys, noises = [], [], []
    for _ in range(4):
        c = rng.integers(0, 50, size=k)
        c[-1] = c[0]  # a repeated cell inside the block
        y = rng.normal(size=k)
        nz = rng.uniform(1e-4, 0.05, size=k)
        block.add_many_at(c, y, nz)
        for j in range(k):
            single.add_at(int(c[j]), float(y[j]), float(nz[j]))
        cells += c.tolist()
        ys += y.tolist()
        noises += nz.tolist()
    mean, var = dense_posterior(kernel, pts[cells], np.array(ys), np.array(noises), pts, 0.2)
    np.testing.assert_allclose(block.mean, mean, atol=1e-9)
    np.testing.assert_allclose(block.var, var, atol=1e-9)
    np.testing.assert_allclose(block.mean, single.mean, atol=1e-10)
    np.testing.assert_allclose(block.var, single.var, atol=1e-10)
    assert block.n_observations == 4 * k


def test_block_update_jitters_an_exact_duplicate_of_a_noise_free_reading():
    kernel = RBF(1.0, 1.0)
    pts = np.array([[0.0, 0.0], [1.0, 0.0]])
    gp = IncrementalGP(kernel, pts)
    gp.add_many_at(np.array([0, 0]), np.array([0.5, 0.5]), np.array([0.0, 0.0]))
    assert np.isfinite(gp.mean).all() and gp.var[0] < 1e-6
    assert gp.mean[0] == pytest.approx(0.5, abs=1e-6)


def test_block_update_rejects_non_finite_readings():
    gp = IncrementalGP(RBF(1.0, 1.0), np.zeros((3, 2)))
    with pytest.raises(NumericalError, match="finite"):
        gp.add_many_at(np.array([0, 1]), np.array([np.nan, 0.0]), np.array([0.1, 0.1]))


def test_sparse_form_is_close_to_the_exact_posterior():
    """BatchSparseGP with inducing cells within a third of the length scale: mean and
    variance within a small fraction of the prior's, against the exact form; and the
    inducing cover really covers (every cell within the radius of one)."""
    from aslap.gp.batch import BatchCovarianceGP
    from aslap.gp.incremental import KernelRows
    from aslap.gp.sites import StatePrior
    from aslap.gp.sparse import BatchSparseGP, InducingBasis, inducing_cells

    rng = np.random.default_rng(21)
    g = np.linspace(0, 6, 31)
    pts = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    kernel = RBF(0.05, 1.0)
    rows = KernelRows(kernel, pts)
    ind = inducing_cells(pts, 1.0 / 3)
    d = np.sqrt(((pts[:, None, :] - pts[None, ind, :]) ** 2).sum(-1)).min(axis=1)
    assert d.max() <= 1.0 / 3 + 1e-12 and len(ind) < len(pts) / 3
    exact, sparse = (
        BatchCovarianceGP(StatePrior(rows, [], 0.4), 2, 160),
        BatchSparseGP([InducingBasis(rows, ind)], 0.4, 2, 160),
    )
    for _ in range(40):
        c = rng.integers(0, len(pts), size=(2, 2))
        y, nz = rng.normal(0.4, 0.2, size=(2, 2)), np.full((2, 2), 2e-4)
        exact.add(c, y, nz)
        sparse.add(c, y, nz)
    sd = np.sqrt(0.05)
    assert np.abs(exact.mean - sparse.mean).max() < 1e-3 * sd
    assert np.abs(exact.var - sparse.var).max() < 1e-5 * 0.05
    np.testing.assert_allclose(sparse.observations(1)[0], exact.observations(1)[0])


@pytest.mark.parametrize("length_scale", [1e-6, 1e6])
def test_extreme_length_scales_stay_finite_and_exact(length_scale):
    """ℓ → 0: cells independent (a reading informs only its own cell). ℓ → ∞: one value
    for the whole field (noise-free readings at other cells are duplicates of the first,
    absorbed by jitter, not a crash)."""
    from aslap.gp.batch import BatchGP
    from aslap.gp.incremental import KernelRows
    from aslap.gp.sites import StatePrior

    pts = np.random.default_rng(3).uniform(0, 5, size=(30, 2))
    rows = KernelRows(RBF(0.5, length_scale), pts)
    gp = BatchGP(StatePrior(rows, [], 0.0), 1, 8)
    for c in ([0, 1], [2, 3], [0, 4], [5, 6]):
        gp.add(np.array([c]), np.full((1, 2), 0.3), np.zeros((1, 2)))
    assert np.isfinite(gp.mean).all() and np.isfinite(gp.var).all()
    assert (gp.var >= 0).all() and (gp.var <= 0.5 + 1e-12).all()
    seen = [0, 1, 2, 3, 4, 5, 6]
    np.testing.assert_allclose(gp.mean[0, seen], 0.3, atol=1e-4)
    if length_scale < 1:
        np.testing.assert_allclose(gp.var[0, 7:], 0.5)  # untouched cells keep the prior
        np.testing.assert_allclose(gp.mean[0, 7:], 0.0)
    else:
        np.testing.assert_allclose(gp.mean[0], 0.3, atol=1e-4)  # one value everywhere
        assert gp.var.max() < 1e-4


def test_a_covariance_jitter_cannot_fix_is_a_clear_error():
    from aslap.errors import NumericalError
    from aslap.gp.incremental import cholesky_with_jitter

    A = np.array([[1.0, 0.0], [0.0, -5.0]])  # not a covariance at all
    with pytest.raises(NumericalError, match="not positive definite .* even with jitter"):
        cholesky_with_jitter(A, np.zeros(2), np.ones(2), 7, np.zeros((0, 2)))

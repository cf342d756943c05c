"""The FieldPosterior contract: every form, with and without residual blocks, against an
independent dense solve of the same linear-Gaussian model (R&W eq. 2.22–2.24 over the
stacked state)."""

import numpy as np
import pytest

from aslap.gp.batch import BatchCovarianceGP, BatchGP
from aslap.gp.incremental import KernelRows
from aslap.gp.kernels import RBF
from aslap.gp.sites import Sites, StatePrior
from aslap.gp.sparse import BatchSparseGP, InducingBasis, inducing_cells

MU0 = 0.2


def grid_points(side=9, step=0.5):
    g = np.arange(side) * step
    return np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)


PTS = grid_points()
N = len(PTS)
FIELD = RBF(0.6, 1.1)
RESIDUAL = RBF(1.0, 0.45)


def make(form, blocks):
    """A form with ``blocks`` residual blocks, and the dense model it should equal:
    (prior covariance of the state, map from state to observed vector, the form)."""
    rows = [KernelRows(FIELD, PTS)] + [KernelRows(RESIDUAL, PTS) for _ in range(blocks)]
    if form == "sparse":
        bases = [InducingBasis(r, inducing_cells(PTS, 0.4)) for r in rows]
        f = BatchSparseGP(bases, MU0, 2, 40)
        return f, bases
    prior = StatePrior(rows[0], rows[1:], MU0)
    cls = BatchGP if form == "V" else BatchCovarianceGP
    return cls(prior, 2, 40), rows


def dense_state_prior(rows):
    D = N * len(rows)
    P = np.zeros((D, D))
    for j, r in enumerate(rows):
        P[j * N : (j + 1) * N, j * N : (j + 1) * N] = r.kernel(PTS, PTS)
    return P


def exact_vectors(sites, b, blocks):
    """Observation vectors over the stacked state (k, (1 + blocks)·N) for mission b."""
    k = sites.shape[1]
    phi = np.zeros((k, N * (1 + blocks)))
    for i in range(k):
        c = sites.cells[b, i]
        phi[i, c] = 1.0
        if sites.block[b, i]:
            phi[i, sites.block[b, i] * N + c] += sites.weight[b, i]
    return phi


def random_sites(rng, B, k, blocks):
    cells = rng.integers(0, N, size=(B, k))
    block = rng.integers(0, blocks + 1, size=(B, k)) if blocks else np.zeros((B, k))
    return Sites(cells, block.astype(np.int64), rng.uniform(0.1, 0.4, size=(B, k)))


@pytest.mark.parametrize("blocks", [0, 2])
@pytest.mark.parametrize("form", ["V", "Σ"])
def test_exact_forms_equal_a_dense_solve(form, blocks):
    rng = np.random.default_rng(7 + blocks)
    f, rows = make(form, blocks)
    P = dense_state_prior(rows)
    mean0 = np.zeros(len(P))
    mean0[:N] = MU0
    log = []
    for step in range(6):
        sites = (
            Sites.at(rng.integers(0, N, size=(2, 1)))
            if step == 0
            else random_sites(rng, 2, 3, blocks)
        )
        y, nz = rng.normal(MU0, 0.3, size=sites.shape), rng.uniform(1e-3, 0.02, size=sites.shape)
        f.add(sites, y, nz)
        log.append((sites, y, nz))
    query = random_sites(rng, 2, 4, blocks)
    other = random_sites(rng, 2, 3, blocks)
    for b in range(2):
        Phi = np.concatenate([exact_vectors(s, b, blocks) for s, _, _ in log])
        y = np.concatenate([yy[b] for _, yy, _ in log])
        R = np.diag(np.concatenate([nz[b] for _, _, nz in log]))
        G = P @ Phi.T
        K = Phi @ G + R
        post = P - G @ np.linalg.solve(K, G.T)
        mean = mean0 + G @ np.linalg.solve(K, y - Phi @ mean0)
        np.testing.assert_allclose(f.mean[b], mean[:N], atol=1e-9)
        np.testing.assert_allclose(f.var[b], np.diag(post)[:N], atol=1e-9)
        q, o = exact_vectors(query, b, blocks), exact_vectors(other, b, blocks)
        np.testing.assert_allclose(f.cross_covariance(query)[b], q @ post[:, :N], atol=1e-9)
        np.testing.assert_allclose(f.site_covariance(query, other)[b], q @ post @ o.T, atol=1e-9)
        np.testing.assert_allclose(f.site_variance(query)[b], np.diag(q @ post @ q.T), atol=1e-9)
    np.testing.assert_array_equal(f.site_noise(query), 0.0)
    # Plain cells are sites too.
    cells = rng.integers(0, N, size=(2, 3))
    np.testing.assert_allclose(f.cross_covariance(cells), f.cross_covariance(Sites.at(cells)))


@pytest.mark.parametrize("blocks", [0, 1])
def test_sparse_form_equals_a_dense_fitc_solve(blocks):
    """The inducing-cell form against a dense solve of its own model: u ~ N(0, K_uu) per
    block, a site observes φᵀu, its noise plus each block's FITC residual."""
    rng = np.random.default_rng(3)
    f, bases = make("sparse", blocks)
    sizes = [len(b.inducing) for b in bases]
    U = sum(sizes)
    P = np.zeros((U, U))
    off = np.concatenate([[0], np.cumsum(sizes)])
    for j, b in enumerate(bases):
        P[off[j] : off[j + 1], off[j] : off[j + 1]] = b.Kuu

    def vectors(sites, b):
        phi = np.zeros((sites.shape[1], U))
        resid = np.zeros(sites.shape[1])
        for i in range(sites.shape[1]):
            c = sites.cells[b, i]
            phi[i, : off[1]] = bases[0].A[c]
            resid[i] = bases[0].residual[c]
            j = sites.block[b, i]
            if j:
                w = sites.weight[b, i]
                phi[i, off[j] : off[j + 1]] = w * bases[j].A[c]
                resid[i] += w**2 * bases[j].residual[c]
        return phi, resid

    log = []
    for _ in range(5):
        sites = random_sites(rng, 2, 2, blocks)
        y, nz = rng.normal(MU0, 0.3, size=sites.shape), rng.uniform(1e-3, 0.02, size=sites.shape)
        f.add(sites, y, nz)
        log.append((sites, y, nz))
    query = random_sites(rng, 2, 3, blocks)
    A0 = bases[0].A
    for b in range(2):
        parts = [vectors(s, b) for s, _, _ in log]
        Phi = np.concatenate([p for p, _ in parts])
        R = np.diag(
            np.concatenate([nz[b] + r for (_, r), (_, _, nz) in zip(parts, log, strict=True)])
        )
        y = np.concatenate([yy[b] for _, yy, _ in log])
        G = P @ Phi.T
        K = Phi @ G + R
        post = P - G @ np.linalg.solve(K, G.T)
        mu = G @ np.linalg.solve(K, y - MU0)
        np.testing.assert_allclose(f.mean[b], MU0 + A0 @ mu[: off[1]], atol=1e-9)
        prior = FIELD.diag(PTS)
        explained = A0 @ (bases[0].Kuu - post[: off[1], : off[1]]) @ A0.T
        np.testing.assert_allclose(f.var[b], prior - np.diag(explained), atol=1e-9)
        qv, qr = vectors(query, b)
        np.testing.assert_allclose(
            f.cross_covariance(query)[b], qv @ post[:, : off[1]] @ A0.T, atol=1e-9
        )
        np.testing.assert_allclose(f.site_covariance(query, query)[b], qv @ post @ qv.T, atol=1e-9)
        np.testing.assert_allclose(f.site_noise(query)[b], qr, atol=1e-12)


@pytest.mark.parametrize("form", ["V", "Σ", "sparse"])
def test_one_reading_lowers_the_variance_by_the_closed_form(form):
    """The rank-1 reduction ΔV(x) = C(x, c)² / (v_c + ν) (C: cross_covariance, v_c:
    site_variance plus site_noise) is exactly what conditioning on one reading does."""
    rng = np.random.default_rng(11)
    f, _ = make(form, 1)
    for _ in range(3):
        f.add(random_sites(rng, 2, 2, 1), rng.normal(size=(2, 2)), np.full((2, 2), 0.01))
    site = random_sites(rng, 2, 1, 1)
    nu = np.full((2, 1), 0.004)
    C = f.cross_covariance(site)[:, 0]
    denom = f.site_variance(site) + f.site_noise(site) + nu
    expected = f.var - C**2 / denom
    f.add(site, rng.normal(size=(2, 1)), nu)
    np.testing.assert_allclose(f.var, expected, atol=1e-12)


@pytest.mark.parametrize("form", ["V", "Σ", "sparse"])
def test_more_readings_than_the_capacity_grow_the_record(form):
    """A field session does not know its readings in advance: a form built for 2
    readings per mission takes 9, and equals one built for 40, bit for bit."""
    rows = [KernelRows(FIELD, PTS), KernelRows(RESIDUAL, PTS)]
    if form == "sparse":
        bases = [InducingBasis(r, inducing_cells(PTS, 0.4)) for r in rows]
        small, big = BatchSparseGP(bases, MU0, 2, 2), BatchSparseGP(bases, MU0, 2, 40)
    else:
        cls = BatchGP if form == "V" else BatchCovarianceGP
        prior = StatePrior(rows[0], rows[1:], MU0)
        small, big = cls(prior, 2, 2), cls(prior, 2, 40)
    rng = np.random.default_rng(5)
    for _ in range(3):
        cells = rng.integers(0, N, (2, 3))
        sites = Sites(cells, rng.integers(0, 2, (2, 3)), rng.uniform(0.2, 0.9, (2, 3)))
        y, noise = rng.normal(size=(2, 3)), np.full((2, 3), 0.05)
        small.add(sites, y, noise)
        big.add(sites, y, noise)
    assert small.n_observations == 9
    np.testing.assert_array_equal(small.mean, big.mean)
    np.testing.assert_array_equal(small.var, big.var)
    for a, b in zip(small.observations(1), big.observations(1), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("k", [3, 6])  # by hand (k ≤ 4) and by LAPACK
@pytest.mark.parametrize("form", ["V", "Σ", "sparse"])
def test_infinite_noise_is_no_observation(form, k):
    """A robot that reads nothing (its mission over) is an observation of infinite
    noise: the posterior is unchanged where every reading is absent, to the bit, and
    equals the update by the present ones alone where some are."""
    rng = np.random.default_rng(3)
    f, _ = make(form, 1)
    g, _ = make(form, 1)
    for _ in range(2):
        sites = random_sites(rng, 2, k, 1)
        y, noise = rng.normal(size=(2, k)), np.full((2, k), 0.02)
        f.add(sites, y, noise)
        g.add(sites, y, noise)
    before = f.mean.copy(), f.var.copy()
    f.add(random_sites(rng, 2, k, 1), rng.normal(size=(2, k)), np.full((2, k), np.inf))
    np.testing.assert_array_equal(f.mean, before[0])
    np.testing.assert_array_equal(f.var, before[1])
    # Some present: the same as the present ones alone (mission 0 reads 0 and 2 of k,
    # mission 1 every one).
    sites = random_sites(rng, 2, k, 1)
    y, noise = rng.normal(size=(2, k)), np.full((2, k), 0.03)
    absent = np.zeros((2, k), dtype=bool)
    absent[0, [1, 3 if k > 3 else 1]] = True
    f.add(sites, y, np.where(absent, np.inf, noise))
    keep = [i for i in range(k) if not absent[0, i]]
    one = Sites(sites.cells[:, keep], sites.block[:, keep], sites.weight[:, keep])
    g.add(one, y[:, keep], noise[:, keep])
    assert np.isfinite(f.mean).all() and np.isfinite(f.var).all()
    np.testing.assert_allclose(f.mean[0], g.mean[0], atol=1e-12)
    np.testing.assert_allclose(f.var[0], g.var[0], atol=1e-12)

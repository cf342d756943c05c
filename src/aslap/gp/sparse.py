"""A sparse GP for grids too large for the exact forms: inducing cells, FITC readings.

The exact forms (:class:`~aslap.gp.batch.BatchGP`, O(k·m·n) per update and m·n memory;
:class:`~aslap.gp.batch.BatchCovarianceGP`, O(k·n²) and n²) both grow with the number of
cells n times either the readings m or n. The fields' kernels are smooth on the scale of
a fine grid (Lac Hertel: length scales of about 40 m), so the field is well represented
by its values u at a sparse set of inducing cells, f ≈ A u with A = K_nu K_uu⁻¹. The
belief over u is kept exactly (a u × u covariance per mission); a reading at cell c is
an observation of a_cᵀ u with its noise plus the prior variance the inducing cells do not
explain there, k_cc − a_cᵀ k_uc (the FITC likelihood). Per update of k readings: O(k·n·u)
for the cell means and variances, O(k·u²) for the belief; memory n·u shared, u² per
mission. With inducing cells at most half a length scale apart the approximation error is
far below the sensors' noise (measured by the tests against the exact posterior).

Written by hand for the same reason as the exact forms: no library updates a sparse GP
incrementally at fixed prediction cells.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, cho_solve

from aslap.errors import NumericalError
from aslap.gp.batch import _cholesky
from aslap.gp.incremental import _PIVOT_FLOOR, KernelRows, _cholesky_with_jitter

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


def inducing_cells(points: Array, spacing: float) -> IntArray:
    """Indices of cells at most ``spacing`` apart covering ``points`` (greedy: a cell is
    added when no chosen cell lies within ``spacing`` of it), in a fixed order."""
    points = np.asarray(points, dtype=np.float64)
    order = np.lexsort((points[:, 0], points[:, 1]))
    chosen: list[int] = []
    nearest = np.full(len(points), np.inf)
    for i in order:
        if nearest[i] > spacing:
            chosen.append(int(i))
            d = np.sqrt(((points - points[i]) ** 2).sum(axis=1))
            np.minimum(nearest, d, out=nearest)
    return np.array(sorted(chosen), dtype=np.int64)


class InducingBasis:
    """What every mission on one grid shares: A = K_nu K_uu⁻¹ and the residual prior
    variance k_nn − diag(A K_un) per cell."""

    def __init__(self, rows: KernelRows, inducing: IntArray, jitter: float = 1e-8):
        self.rows = rows
        self.inducing = np.asarray(inducing, dtype=np.int64)
        kernel, pts = rows.kernel, rows.points
        amp = float(kernel.diag(pts[:1])[0])
        Kuu = kernel(pts[self.inducing], pts[self.inducing])
        Kuu[np.diag_indices_from(Kuu)] += jitter * amp
        Knu = kernel(pts, pts[self.inducing])  # (n, u)
        self.A = cho_solve(cho_factor(Kuu, lower=True), Knu.T).T  # (n, u)
        self.Kuu = Kuu
        prior = kernel.diag(pts).astype(np.float64)
        self.residual = np.maximum(prior - np.einsum("nu,nu->n", self.A, Knu), 0.0)
        self.prior = prior


class BatchSparseGP:
    """Posteriors of one field for B missions at n cells through u inducing cells.

    Same interface as :class:`~aslap.gp.batch.BatchGP`.
    """

    def __init__(self, basis: InducingBasis, prior_mean: float, batch: int, capacity: int):
        self.basis = basis
        self.rows = basis.rows
        self.prior_mean = float(prior_mean)
        n, u = basis.A.shape
        self._cov_u = np.tile(basis.Kuu, (batch, 1, 1))  # belief over the inducing values
        self._mean_u = np.zeros((batch, u))  # relative to the prior mean
        self._prior_var = basis.prior
        self._cells = np.zeros((batch, capacity), dtype=np.int64)
        self._y = np.zeros((batch, capacity))
        self._noise = np.zeros((batch, capacity))
        self._m = 0
        self.mean = np.full((batch, n), self.prior_mean)
        self.var = np.tile(basis.prior, (batch, 1))

    @property
    def n_observations(self) -> int:
        return self._m

    def observations(self, b: int) -> tuple[Array, Array, Array]:
        """Mission b's (positions (m, d), values (m,), noise variances (m,)), copies."""
        m = self._m
        cells = self._cells[b, :m]
        return self.rows.points[cells].copy(), self._y[b, :m].copy(), self._noise[b, :m].copy()

    def add(self, cells: IntArray, y: Array, noise: Array) -> None:
        """Condition mission b on readings y[b] (k,) at cells[b] with noise[b], every b."""
        cells = np.asarray(cells, dtype=np.int64)
        B, k = cells.shape
        if not (np.isfinite(y).all() and np.isfinite(noise).all() and (noise >= 0).all()):
            raise NumericalError("observations must be finite with noise ≥ 0")
        m = self._m
        if m + k > self._cells.shape[1]:
            raise ValueError(f"capacity {self._cells.shape[1]} exceeded")
        A = self.basis.A
        Ac = A[cells]  # (B, k, u)
        P = self._cov_u @ Ac.transpose(0, 2, 1)  # (B, u, k): Σ_u a_c
        S = Ac @ P  # (B, k, k): prior-projected covariance at the cells
        # FITC: each reading also carries the prior variance the inducing cells miss.
        eff = np.asarray(noise, dtype=np.float64) + self.basis.residual[cells]
        kxx = self._prior_var[cells]
        L, eff = _factor(S, eff, kxx, m)
        r = y - self.prior_mean - np.einsum("bku,bu->bk", Ac, self._mean_u)
        # W = P L⁻ᵀ (u × k), q = L⁻¹ r, by forward substitution over the k readings.
        Wt = np.empty((B, k, P.shape[1]))
        q = np.empty((B, k))
        Pt = P.transpose(0, 2, 1)
        for i in range(k):
            pi, ri = Pt[:, i], r[:, i]
            if i:
                pi = pi - np.einsum("bj,bju->bu", L[:, i, :i], Wt[:, :i])
                ri = ri - np.einsum("bj,bj->b", L[:, i, :i], q[:, :i])
            Wt[:, i] = pi / L[:, i, i, None]
            q[:, i] = ri / L[:, i, i]
        self._cov_u -= Wt.transpose(0, 2, 1) @ Wt
        self._mean_u += np.einsum("bku,bk->bu", Wt, q)
        AW = Wt @ A.T  # (B, k, n): the update's effect at every cell
        self.mean += np.einsum("bkn,bk->bn", AW, q)
        self.var -= np.einsum("bkn,bkn->bn", AW, AW)
        np.maximum(self.var, 0.0, out=self.var)
        self._cells[:, m : m + k] = cells
        self._y[:, m : m + k] = y
        self._noise[:, m : m + k] = noise
        self._m = m + k


def _factor(S: Array, noise: Array, kxx: Array, m: int) -> tuple[Array, Array]:
    """Cholesky factors of S + diag(noise) for every mission (jitter where needed)."""
    k = S.shape[1]
    idx = np.arange(k)
    M = S.copy()
    M[:, idx, idx] += noise
    L, ok = _cholesky(M, _PIVOT_FLOOR * kxx)
    for b in np.flatnonzero(~ok):
        L[b], noise[b] = _cholesky_with_jitter(S[b], noise[b], kxx[b], m, np.zeros((0, 2)))
    return L, noise

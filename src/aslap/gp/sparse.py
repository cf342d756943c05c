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

from aslap.gp.batch import BatchPosterior, forward_substitution
from aslap.gp.incremental import KernelRows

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


class BatchSparseGP(BatchPosterior):
    """Posteriors of one field for B missions at n cells through u inducing cells.

    Same interface as :class:`~aslap.gp.batch.BatchGP`.
    """

    def __init__(self, basis: InducingBasis, prior_mean: float, batch: int, capacity: int):
        super().__init__(basis.rows, prior_mean, batch, capacity)
        self.basis = basis
        u = basis.A.shape[1]
        self._cov_u = np.tile(basis.Kuu, (batch, 1, 1))  # belief over the inducing values
        self._mean_u = np.zeros((batch, u))  # relative to the prior mean

    def add(self, cells: IntArray, y: Array, noise: Array) -> None:
        """Condition mission b on readings y[b] (k,) at cells[b] with noise[b], every b."""
        cells = self._start(cells, y, noise)
        B, k = cells.shape
        A = self.basis.A
        Ac = A[cells]  # (B, k, u)
        P = self._cov_u @ Ac.transpose(0, 2, 1)  # (B, u, k): Σ_u a_c
        S = Ac @ P  # (B, k, k): prior-projected covariance at the cells
        # FITC: each reading also carries the prior variance the inducing cells miss.
        eff = np.asarray(noise, dtype=np.float64) + self.basis.residual[cells]
        L, eff = self._factor(S, eff, self._prior_var[cells])
        r = y - self.prior_mean - np.einsum("bku,bu->bk", Ac, self._mean_u)
        Wt, q = np.empty((B, k, P.shape[1])), np.empty((B, k))  # Wᵀ = L⁻¹ Pᵀ, q = L⁻¹ r
        forward_substitution(L, P.transpose(0, 2, 1), r, Wt, q)
        self._cov_u -= Wt.transpose(0, 2, 1) @ Wt
        self._mean_u += np.einsum("bku,bk->bu", Wt, q)
        self._finish(cells, y, noise, Wt @ A.T, q)  # Wᵀ Aᵀ: the effect at every cell

    def cross_covariance(self, cells: IntArray) -> Array:
        """Posterior covariance between cells (B, k) and every cell, (B, k, n): the prior
        covariance less what the readings explain through the inducing cells,
        k(c, ·) − a_cᵀ (K_uu − Σ_u) Aᵀ (the same approximation as :attr:`var`)."""
        cells = np.asarray(cells, dtype=np.int64)
        B, k = cells.shape
        A = self.basis.A
        explained = self.basis.Kuu[None] - self._cov_u  # (B, u, u)
        out = self.rows.rows(cells.reshape(-1)).reshape(B, k, -1)
        out -= (A[cells] @ explained) @ A.T
        return out

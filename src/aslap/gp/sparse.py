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
from aslap.gp.sites import Sites, StatePrior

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
    """Posteriors of one field for B missions at n cells through inducing cells.

    Same interface as :class:`~aslap.gp.batch.BatchGP`. The state is the concatenated
    inducing values of every block (the field's, then any residual blocks'); a site
    observes φᵀ u with φ = [a_c, w·a′_c] (each block's projection row at the site's
    cell), plus each block's FITC residual as independent noise.

    Parameters
    ----------
    bases : list of InducingBasis
        Block 0 the field's, then the residual blocks' (unit variance).
    prior_mean : float
        The field's prior mean.
    """

    _fixed = ("mean", "var", "_cov_u", "_mean_u")

    def __init__(self, bases: list[InducingBasis], prior_mean: float, batch: int, capacity: int):
        prior = StatePrior(bases[0].rows, [b.rows for b in bases[1:]], prior_mean)
        super().__init__(prior, batch, capacity)
        self.bases = bases
        sizes = [b.A.shape[1] for b in bases]
        self._offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        U = int(self._offsets[-1])
        self._cov_u = np.zeros((batch, U, U))  # belief over the inducing values
        for j, b in enumerate(bases):
            sl = slice(self._offsets[j], self._offsets[j + 1])
            self._cov_u[:, sl, sl] = b.Kuu
        self._mean_u = np.zeros((batch, U))  # relative to the prior mean

    @property
    def basis(self) -> InducingBasis:
        """The field's own inducing basis."""
        return self.bases[0]

    def _phi(self, sites: Sites) -> Array:
        """Each site's projection onto the inducing values: (B, k, U)."""
        A0 = self.bases[0].A
        if len(self.bases) == 1:
            return A0[sites.cells]
        B, k = sites.shape
        out = np.zeros((B, k, self._mean_u.shape[1]))
        out[:, :, : self._offsets[1]] = A0[sites.cells]
        for j in np.unique(sites.block[sites.block > 0]).tolist():
            bi, ki = np.nonzero(sites.block == j)
            sl = slice(self._offsets[j], self._offsets[j + 1])
            out[bi, ki, sl] = sites.weight[bi, ki, None] * self.bases[j].A[sites.cells[bi, ki]]
        return out

    def site_noise(self, sites: Sites | IntArray) -> Array:
        """The FITC residual each observation at the sites carries as noise: (B, k)."""
        sites = Sites.of(sites)
        out = self.bases[0].residual[sites.cells]
        for j in np.unique(sites.block[sites.block > 0]).tolist():
            bi, ki = np.nonzero(sites.block == j)
            out[bi, ki] += sites.weight[bi, ki] ** 2 * self.bases[j].residual[sites.cells[bi, ki]]
        return out

    def add(self, sites: Sites | IntArray, y: Array, noise: Array) -> None:
        """Condition mission b on observations y[b] (k,) at sites (cells[b]) with
        noise[b], every b."""
        sites = self._start(sites, y, noise)
        B, k = sites.shape
        Ac = self._phi(sites)  # (B, k, U)
        P = self._cov_u @ Ac.transpose(0, 2, 1)  # (B, U, k): Σ_u φ
        S = Ac @ P  # (B, k, k): prior-projected covariance at the sites
        # FITC: each reading also carries the prior variance the inducing cells miss.
        eff = np.asarray(noise, dtype=np.float64) + self.site_noise(sites)
        L, eff = self._factor(S, eff, self.prior.site_variance(sites))
        r = y - self.prior_mean - np.einsum("bku,bu->bk", Ac, self._mean_u)
        Wt, q = np.empty((B, k, P.shape[1])), np.empty((B, k))  # Wᵀ = L⁻¹ Pᵀ, q = L⁻¹ r
        forward_substitution(L, P.transpose(0, 2, 1), r, Wt, q)
        self._cov_u -= Wt.transpose(0, 2, 1) @ Wt
        self._mean_u += np.einsum("bku,bk->bu", Wt, q)
        A0 = self.bases[0].A
        effect = Wt[:, :, : self._offsets[1]] @ A0.T  # the effect at every cell
        self._finish(sites, y, noise, effect, q)

    def cross_covariance(self, sites: Sites | IntArray) -> Array:
        """Covariance between the site values (B, k) and the field at every cell through
        the inducing values, φᵀ Σ_u Aᵀ: (B, k, n), what a reading at the sites can
        explain (the reduction of :attr:`var` an observation makes is its square over
        the site's variance plus noise)."""
        Phi = self._phi(Sites.of(sites))
        u0 = self._offsets[1]
        return (Phi @ self._cov_u[:, :, :u0]) @ self.bases[0].A.T

    def site_covariance(self, a: Sites | IntArray, b: Sites | IntArray) -> Array:
        """Covariance between two sets of site values through the inducing values,
        (B, k_a, k_b) (each observation's FITC residual is noise: :meth:`site_noise`)."""
        Pa, Pb = self._phi(Sites.of(a)), self._phi(Sites.of(b))
        return Pa @ self._cov_u @ Pb.transpose(0, 2, 1)

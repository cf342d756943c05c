"""B independent exact GPs over the same cells, conditioned in lock-step.

An experiment runs many missions on one world; each step of each mission conditions every
field on a few readings at cells. :class:`~aslap.gp.incremental.IncrementalGP` does that
for one mission, but at a few hundred cells one update is a dozen small numpy calls whose
overhead outweighs the arithmetic. Here the B missions' factors are stacked, so every
call covers all B missions: the same mathematics (the whitened cross-covariance
V = L⁻¹ K_X* grows by k rows per update; the new rows of L are V[:, cells]ᵀ and the
Cholesky factor of the posterior covariance at the cells plus noise), without L itself,
which an update at cells never needs.

Written by hand because no library keeps per-batch incremental GP factors.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from aslap.errors import NumericalError
from aslap.gp.incremental import PIVOT_FLOOR, KernelRows, cholesky_with_jitter

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


_NO_X = np.zeros((0, 2))


def _batch_index(B: int) -> IntArray:
    """arange(B) as a column, for indexing one entry per mission."""
    return np.arange(B)[:, None]


class BatchPosterior:
    """What the batched forms share: the record of every mission's readings and the
    posterior means and variances at the n cells, shape (B, n)."""

    def __init__(self, rows: KernelRows, prior_mean: float, batch: int, capacity: int):
        self.rows = rows
        self.prior_mean = float(prior_mean)
        self._prior_var = rows.kernel.diag(rows.points).astype(np.float64)
        self._cells = np.zeros((batch, capacity), dtype=np.int64)
        self._y = np.zeros((batch, capacity))
        self._noise = np.zeros((batch, capacity))
        self._m = 0
        self.mean = np.full((batch, len(rows.points)), self.prior_mean)
        self.var = np.tile(self._prior_var, (batch, 1))

    @property
    def n_observations(self) -> int:
        return self._m

    @property
    def batch(self) -> int:
        """B, the number of missions."""
        return self.mean.shape[0]

    def observations(self, b: int) -> tuple[Array, Array, Array]:
        """Mission b's (positions (m, d), values (m,), noise variances (m,)), copies."""
        m = self._m
        cells = self._cells[b, :m]
        return self.rows.points[cells].copy(), self._y[b, :m].copy(), self._noise[b, :m].copy()

    def _start(self, cells: IntArray, y: Array, noise: Array) -> IntArray:
        """Checks common to every update; returns the cells as (B, k) integers."""
        cells = np.asarray(cells, dtype=np.int64)
        if not (np.isfinite(y).all() and np.isfinite(noise).all() and (noise >= 0).all()):
            raise NumericalError("observations must be finite with noise ≥ 0")
        if self._m + cells.shape[1] > self._cells.shape[1]:
            raise ValueError(f"capacity {self._cells.shape[1]} exceeded")
        return cells

    def _finish(self, cells: IntArray, y: Array, noise: Array, effect: Array, q: Array) -> None:
        """Record the readings; the posterior at the cells gains effect (B, k, n) weighted
        by the whitened residuals q (B, k) in its mean and loses Σ effect² in its
        variance."""
        m, k = self._m, cells.shape[1]
        self._cells[:, m : m + k] = cells
        self._y[:, m : m + k] = y
        self._noise[:, m : m + k] = noise
        self._m = m + k
        self.mean += np.einsum("bk,bkn->bn", q, effect)
        self.var -= np.einsum("bkn,bkn->bn", effect, effect)
        # Round-off can push a fully explained variance a hair below zero.
        np.maximum(self.var, 0.0, out=self.var)

    def _factor(self, A: Array, noise: Array, kxx: Array) -> tuple[Array, Array]:
        """Cholesky factors of A + diag(noise) for every mission; missions whose pivot
        falls below the floor get escalating jitter, one by one (rare).

        The arithmetic per mission does not depend on the batch (so a mission's result
        does not depend on the missions batched with it)."""
        k = A.shape[1]
        M = A.copy()
        idx = np.arange(k)
        M[:, idx, idx] += noise
        L, ok = _cholesky(M, PIVOT_FLOOR * kxx)
        for b in np.flatnonzero(~ok):
            L[b], noise[b] = cholesky_with_jitter(A[b], noise[b], kxx[b], self._m, _NO_X)
        return L, noise


def forward_substitution(L: Array, R: Array, r: Array, X: Array, q: Array) -> None:
    """Solve L X = R (B, k, ·) and L q = r (B, k) for lower-triangular L (B, k, k) by
    forward substitution over the k rows (a team's size), all missions at once; X and q
    are written in place."""
    for i in range(L.shape[1]):
        Ri, ri = R[:, i], r[:, i]
        if i:
            Ri = Ri - np.einsum("bj,bjn->bn", L[:, i, :i], X[:, :i])
            ri = ri - np.einsum("bj,bj->b", L[:, i, :i], q[:, :i])
        X[:, i] = Ri / L[:, i, i, None]
        q[:, i] = ri / L[:, i, i]


class BatchGP(BatchPosterior):
    """Posteriors of one field for B missions at the same n cells.

    Parameters
    ----------
    kernel_rows : KernelRows
        The field's kernel between the cells.
    prior_mean : float
    batch : int
        B.
    capacity : int
        Observations each mission will hold at most (known from the horizon).
    """

    def __init__(self, kernel_rows: KernelRows, prior_mean: float, batch: int, capacity: int):
        super().__init__(kernel_rows, prior_mean, batch, capacity)
        self._V = np.zeros((batch, capacity, len(kernel_rows.points)))
        self._w = np.zeros((batch, capacity))

    def add(self, cells: IntArray, y: Array, noise: Array) -> None:
        """Condition mission b on readings y[b] (k,) at cells[b] with noise[b], every b.

        All arrays have shape (B, k). Equivalent to k one-at-a-time updates per mission.
        """
        cells = self._start(cells, y, noise)
        B, k = cells.shape
        m = self._m
        Kc = self.rows.rows(cells.reshape(-1)).reshape(B, k, -1)  # (B, k, n)
        V = self._V[:, :m]
        bi = _batch_index(B)
        VcT = V[bi, :, cells]  # (B, k, m): advanced indices first
        A = Kc[bi, :, cells].transpose(0, 2, 1) - VcT @ VcT.transpose(0, 2, 1)  # (B, k, k)
        L22, noise = self._factor(A, np.array(noise, dtype=np.float64), self._prior_var[cells])
        r = y - self.prior_mean - (VcT @ self._w[:, :m, None])[..., 0]  # (B, k)
        R = Kc
        R -= VcT @ V  # (B, k, n): posterior cross-covariances
        Vnew, wnew = self._V[:, m : m + k], self._w[:, m : m + k]
        forward_substitution(L22, R, r, Vnew, wnew)
        self._finish(cells, y, noise, Vnew, wnew)

    def cross_covariance(self, cells: IntArray) -> Array:
        """Posterior covariance between cells (B, k) of each mission and every cell:
        K(c, ·) − V[:, c]ᵀ V, shape (B, k, n)."""
        cells = np.asarray(cells, dtype=np.int64)
        B, k = cells.shape
        V = self._V[:, : self._m]
        out = self.rows.rows(cells.reshape(-1)).reshape(B, k, -1)
        out -= V[_batch_index(B), :, cells] @ V
        return out


def _cholesky(M: Array, floor: Array) -> tuple[Array, Array]:
    """Lower Cholesky factors of a stack (B, k, k) and which missions' pivots all exceed
    ``floor`` (B, k). Small blocks by hand, elementwise over the batch (cheaper than
    LAPACK's per-matrix calls at a team's k); larger ones by LAPACK."""
    B, k, _ = M.shape
    if k > _HAND:
        try:
            L = np.linalg.cholesky(M)
        except np.linalg.LinAlgError:
            return np.zeros_like(M), np.zeros(B, dtype=bool)
        idx = np.arange(k)
        return L, (L[:, idx, idx] ** 2 > floor).all(axis=1)
    L = np.zeros_like(M)
    ok = np.ones(B, dtype=bool)
    for i in range(k):
        for j in range(i + 1):
            v = M[:, i, j] - (L[:, i, :j] * L[:, j, :j]).sum(axis=1)
            if i == j:
                ok &= v > floor[:, i]
                L[:, i, i] = np.sqrt(np.where(ok, v, 1.0))
            else:
                L[:, i, j] = v / L[:, j, j]
    return L, ok


_HAND = 4  # blocks up to this size are factorised by hand


class BatchCovarianceGP(BatchPosterior):
    """The same posteriors as :class:`BatchGP`, kept as the n × n posterior covariance.

    Every reading falls on a cell, so the posterior is fully described by the covariance
    Σ between the n cells and the mean; k readings at cells c with noise ν update them by
    the block Sherman–Morrison formula

        Σ ← Σ − W Wᵀ,   W = Σ[:, c] L⁻ᵀ,   L Lᵀ = Σ[c, c] + diag(ν),
        μ ← μ + W L⁻¹ (y − μ[c]),

    O(k·n²) per update whatever the number m of readings so far, against O(k·m·n) for
    the whitened cross-covariance of :class:`BatchGP`: the cheaper form once m > n (many
    robots or long horizons), at n² memory per mission.
    """

    def __init__(self, kernel_rows: KernelRows, prior_mean: float, batch: int, capacity: int):
        super().__init__(kernel_rows, prior_mean, batch, capacity)
        n = len(kernel_rows.points)
        self._cov = np.tile(kernel_rows.rows(np.arange(n)), (batch, 1, 1))  # (B, n, n)

    def add(self, cells: IntArray, y: Array, noise: Array) -> None:
        """As :meth:`BatchGP.add`."""
        cells = self._start(cells, y, noise)
        B, k = cells.shape
        bi = _batch_index(B)
        G = self._cov[bi, cells]  # (B, k, n): rows Σ[c, :] (= columns, Σ symmetric)
        A = G[bi, :, cells].transpose(0, 2, 1)  # (B, k, k): Σ[c, c]
        L, noise = self._factor(A, np.array(noise, dtype=np.float64), self._prior_var[cells])
        r = y - self.mean[bi, cells]  # (B, k)
        Wt, u = np.empty_like(G), np.empty_like(r)  # Wᵀ = L⁻¹ G, u = L⁻¹ r
        forward_substitution(L, G, r, Wt, u)
        self._cov -= Wt.transpose(0, 2, 1) @ Wt
        self._finish(cells, y, noise, Wt, u)

    def cross_covariance(self, cells: IntArray) -> Array:
        """Posterior covariance between cells (B, k) and every cell: rows of Σ, (B, k, n)."""
        cells = np.asarray(cells, dtype=np.int64)
        return self._cov[_batch_index(len(cells)), cells]

"""B independent exact GPs over the same cells, conditioned in lock-step.

An experiment runs many missions on one world; each step of each mission conditions every
field on a few readings at cells. :class:`~aslap.gp.incremental.IncrementalGP` does that
for one mission, but at a few hundred cells one update is a dozen small numpy calls whose
overhead outweighs the arithmetic. Here the B missions' factors are stacked, so every
call covers all B missions: the same mathematics (the whitened cross-covariance
V = L⁻¹ K_X* grows by k rows per update; the new rows of L are V[:, cells]ᵀ and the
Cholesky factor of the posterior covariance at the cells plus noise), without L itself,
which an update at cells never needs.

A field's state may carry residual blocks besides the field at the cells (see
:mod:`aslap.gp.sites`); observations are then :class:`~aslap.gp.sites.Sites`, and the
same formulas hold with the columns of V and the rows of the prior taken as each site's
combination of state entries.

Written by hand because no library keeps per-batch incremental GP factors.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from aslap.errors import NumericalError
from aslap.gp.incremental import PIVOT_FLOOR, cholesky_with_jitter
from aslap.gp.sites import Sites, StatePrior

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


_NO_X = np.zeros((0, 2))


def _batch_index(B: int) -> IntArray:
    """arange(B) as a column, for indexing one entry per mission."""
    return np.arange(B)[:, None]


class BatchPosterior:
    """What the batched forms share: the record of every mission's observations and the
    posterior means and variances of the field at the n cells, shape (B, n).

    Parameters
    ----------
    prior : StatePrior
        The field's kernel between the cells (and any residual blocks).
    batch : int
        B.
    capacity : int
        Observations each mission is expected to hold (known from a simulation's
        horizon); the record grows, by doubling, if more come (a field session).
    """

    #: Attributes whose second axis runs over the observations (grown together).
    _per_observation: tuple[str, ...] = ("_cells", "_y", "_noise")
    #: The other arrays that, with the prior, are the whole posterior (checkpoints).
    _fixed: tuple[str, ...] = ("mean", "var")

    def __init__(self, prior: StatePrior, batch: int, capacity: int):
        self.prior = prior
        self.prior_mean = prior.mean
        self._prior_var = prior.diag[: prior.n]
        self._cells = np.zeros((batch, capacity), dtype=np.int64)
        self._y = np.zeros((batch, capacity))
        self._noise = np.zeros((batch, capacity))
        self._m = 0
        self.mean = np.full((batch, prior.n), self.prior_mean)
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
        return self.prior.points[cells].copy(), self._y[b, :m].copy(), self._noise[b, :m].copy()

    def state_arrays(self) -> dict[str, Array]:
        """The posterior as arrays (copies), for :meth:`load_state`: the observations'
        record up to the last one and the form's own state. Restored on a form built
        from the same prior, every later update gives the same bits as if the form had
        never been saved."""
        m = self._m
        out = {name: getattr(self, name)[:, :m].copy() for name in self._per_observation}
        return out | {name: getattr(self, name).copy() for name in self._fixed}

    def load_state(self, arrays: dict[str, Array]) -> None:
        """Take the posterior :meth:`state_arrays` gave (a ValueError names an array
        that is missing or of the wrong shape or type)."""
        m = np.shape(arrays.get("_cells", ()))[1:2]
        m = int(m[0]) if m else -1
        if m < 0:
            raise ValueError("the field's state has no observation record")
        if m > self._cells.shape[1]:
            self._grow(m)
        for name in (*self._per_observation, *self._fixed):
            if name not in arrays:
                raise ValueError(f"the field's state has no {name}")
            a = np.asarray(arrays[name])
            target = getattr(self, name)
            want = target[:, :m] if name in self._per_observation else target
            if a.shape != want.shape or a.dtype != want.dtype:
                raise ValueError(
                    f"the field's {name} has shape {a.shape} ({a.dtype}); expected "
                    f"{want.shape} ({want.dtype})"
                )
            want[...] = a  # in place: views such as the covariance form's mean stay views
        self._m = m

    def _start(self, sites: Sites | IntArray, y: Array, noise: Array) -> Sites:
        """Checks common to every update; returns the sites."""
        sites = Sites.of(sites)
        # Infinite noise is no observation: its pivot is inf, so its row of the factor's
        # inverse is zero and the posterior does not change (a robot that reads nothing).
        if not (np.isfinite(y).all() and not np.isnan(noise).any() and (noise >= 0).all()):
            raise NumericalError("observations must be finite with noise ≥ 0")
        need = self._m + sites.shape[1]
        if need > self._cells.shape[1]:
            self._grow(max(need, 2 * self._cells.shape[1]))
        return sites

    def _grow(self, capacity: int) -> None:
        """Room for ``capacity`` observations per mission (the recorded ones kept)."""
        for name in self._per_observation:
            old = getattr(self, name)
            new = np.zeros((old.shape[0], capacity, *old.shape[2:]), dtype=old.dtype)
            new[:, : self._m] = old[:, : self._m]
            setattr(self, name, new)

    def _finish(self, sites: Sites, y: Array, noise: Array, effect: Array, q: Array) -> None:
        """Record the observations; the field at the cells gains effect (B, k, n)
        weighted by the whitened residuals q (B, k) in its mean and loses Σ effect² in
        its variance."""
        m, k = self._m, sites.shape[1]
        self._cells[:, m : m + k] = sites.cells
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

    def site_variance(self, sites: Sites | IntArray) -> Array:
        """Posterior variance of the site values (without their noise): (B, k)."""
        sites = Sites.of(sites)
        return np.einsum("bkk->bk", self.site_covariance(sites, sites)).copy()

    def site_noise(self, sites: Sites | IntArray) -> Array:
        """Noise the form itself adds to an observation at the sites (none: exact)."""
        return np.zeros(Sites.of(sites).shape)

    def covariances(self, sites: Sites | IntArray) -> tuple[Array, Array]:
        """:meth:`cross_covariance` and :meth:`site_covariance` of the sites with
        themselves, (B, k, n) and (B, k, k), what a planner asks for its candidates (a
        form may share work between the two; the values are the same bits)."""
        sites = Sites.of(sites)
        return self.cross_covariance(sites), self.site_covariance(sites, sites)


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
    """Posteriors of one field for B missions at the same n cells, kept as the whitened
    cross-covariance V = L⁻¹ K(observations, state) (m × size per mission)."""

    _per_observation = (*BatchPosterior._per_observation, "_V", "_w")

    def to_covariance(self) -> BatchCovarianceGP:
        """The same posterior kept as Σ (:class:`BatchCovarianceGP`), for when the
        observations have come to outnumber the state's size: Σ = K − VᵀV, the residual
        blocks' mean Vᵀw; the field's mean and variance and the record carried over as
        they are."""
        m, n = self._m, self.prior.n
        out = BatchCovarianceGP(self.prior, self.batch, self._cells.shape[1])
        V = self._V[:, :m]
        out._cov -= V.transpose(0, 2, 1) @ V
        out._state_mean[:, n:] = np.einsum("bm,bms->bs", self._w[:, :m], V[:, :, n:])
        out.mean[...] = self.mean
        out.var[...] = self.var
        for name in BatchPosterior._per_observation:
            getattr(out, name)[:, :m] = getattr(self, name)[:, :m]
        out._m = m
        return out

    def __init__(self, prior: StatePrior, batch: int, capacity: int):
        super().__init__(prior, batch, capacity)
        self._V = np.zeros((batch, capacity, prior.size))
        self._w = np.zeros((batch, capacity))

    def _whitened(self, sites: Sites) -> Array:
        """L⁻¹ K(observations, sites) for every mission, transposed: (B, k, m)."""
        return self.prior.gather(self._V[:, : self._m], sites)

    def add(self, sites: Sites | IntArray, y: Array, noise: Array) -> None:
        """Condition mission b on observations y[b] (k,) at sites (cells[b]) with
        noise[b], every b. All arrays have shape (B, k); equivalent to k one-at-a-time
        updates per mission."""
        sites = self._start(sites, y, noise)
        m, k = self._m, sites.shape[1]
        Kc = self.prior.rows(sites)  # (B, k, size)
        V = self._V[:, :m]
        VcT = self._whitened(sites)  # (B, k, m)
        A = self.prior.gather(Kc, sites).transpose(0, 2, 1) - VcT @ VcT.transpose(0, 2, 1)
        kxx = self.prior.site_variance(sites)
        L22, noise = self._factor(A, np.array(noise, dtype=np.float64), kxx)
        r = y - self.prior_mean - (VcT @ self._w[:, :m, None])[..., 0]  # (B, k)
        R = Kc
        R -= VcT @ V  # (B, k, size): posterior cross-covariances
        Vnew, wnew = self._V[:, m : m + k], self._w[:, m : m + k]
        forward_substitution(L22, R, r, Vnew, wnew)
        self._finish(sites, y, noise, Vnew[:, :, : self.prior.n], wnew)

    def cross_covariance(self, sites: Sites | IntArray) -> Array:
        """Posterior covariance between the site values (B, k) of each mission and the
        field at every cell: K(c, ·) − V[:, c]ᵀ V, shape (B, k, n)."""
        sites = Sites.of(sites)
        n = self.prior.n
        out = self.prior.field_rows(sites)
        out -= self._whitened(sites) @ self._V[:, : self._m, :n]
        return out

    def site_covariance(self, a: Sites | IntArray, b: Sites | IntArray) -> Array:
        """Posterior covariance between two sets of sites: (B, k_a, k_b)."""
        a, b = Sites.of(a), Sites.of(b)
        wa = self._whitened(a)
        wb = wa if b is a else self._whitened(b)
        return self.prior.between(a, b) - wa @ wb.transpose(0, 2, 1)

    def covariances(self, sites: Sites | IntArray) -> tuple[Array, Array]:
        """As :meth:`BatchPosterior.covariances`, gathering the sites' whitened columns
        L⁻¹ K(observations, sites) (B, k, m) once for both (the same products as the two
        methods apart, so the same bits)."""
        sites = Sites.of(sites)
        w = self._whitened(sites)
        cross = self.prior.field_rows(sites)
        cross -= w @ self._V[:, : self._m, : self.prior.n]
        return cross, self.prior.between(sites, sites) - w @ w.transpose(0, 2, 1)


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
    """The same posteriors as :class:`BatchGP`, kept as the posterior covariance Σ of
    the state (size × size per mission).

    Every observation combines state entries, so the posterior is fully described by Σ
    and the mean; k observations with rows G = Σ[sites, :] and noise ν update them by the
    block Sherman–Morrison formula

        Σ ← Σ − W Wᵀ,   W = Gᵀ L⁻ᵀ,   L Lᵀ = Σ[sites, sites] + diag(ν),
        μ ← μ + W L⁻¹ (y − μ[sites]),

    O(k·size²) per update whatever the number m of observations so far, against
    O(k·m·size) for the whitened cross-covariance of :class:`BatchGP`: the cheaper form
    once m > size (many robots or long horizons), at size² memory per mission.
    """

    _fixed = ("_state_mean", "var", "_cov")

    def __init__(self, prior: StatePrior, batch: int, capacity: int):
        super().__init__(prior, batch, capacity)
        n = prior.n
        self._cov = np.zeros((batch, prior.size, prior.size))
        self._cov[:, :n] = prior.rows(Sites.at(np.arange(n)[None, :]))[0]
        for j, block in enumerate(prior.blocks[1:], start=1):
            self._cov[:, j * n : (j + 1) * n, j * n : (j + 1) * n] = block.rows(np.arange(n))
        # The state's mean; the field's part is self.mean (a view).
        self._state_mean = np.zeros((batch, prior.size))
        self._state_mean[:, :n] = self.mean
        self.mean = self._state_mean[:, :n]

    def add(self, sites: Sites | IntArray, y: Array, noise: Array) -> None:
        """As :meth:`BatchGP.add`."""
        sites = self._start(sites, y, noise)
        n = self.prior.n
        G = self.prior.gather(self._cov, sites)  # (B, k, size): Σ[sites, :] (Σ symmetric)
        A = self.prior.gather(G, sites).transpose(0, 2, 1)  # (B, k, k): Σ[sites, sites]
        kxx = self.prior.site_variance(sites)
        L, noise = self._factor(A, np.array(noise, dtype=np.float64), kxx)
        r = y - self.prior.gather(self._state_mean, sites)  # (B, k)
        Wt, u = np.empty_like(G), np.empty_like(r)  # Wᵀ = L⁻¹ G, u = L⁻¹ r
        forward_substitution(L, G, r, Wt, u)
        self._cov -= Wt.transpose(0, 2, 1) @ Wt
        if self.prior.size > n:  # the residual blocks' mean (the field's is in _finish)
            self._state_mean[:, n:] += np.einsum("bk,bks->bs", u, Wt[:, :, n:])
        self._finish(sites, y, noise, Wt[:, :, :n], u)

    def cross_covariance(self, sites: Sites | IntArray) -> Array:
        """Posterior covariance between the site values (B, k) and the field at every
        cell: rows of Σ, (B, k, n)."""
        return self.prior.gather(self._cov[:, : self.prior.n], Sites.of(sites))

    def site_covariance(self, a: Sites | IntArray, b: Sites | IntArray) -> Array:
        """Posterior covariance between two sets of sites: (B, k_a, k_b)."""
        G = self.prior.gather(self._cov, Sites.of(a))  # (B, k_a, size)
        return self.prior.gather(G, Sites.of(b)).transpose(0, 2, 1)

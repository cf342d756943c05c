"""Exact GP posterior over a fixed set of prediction points, updated one observation at a
time by appending a row to the Cholesky factor.

Why by hand: every library GP (scikit-learn, GPyTorch, tinygp) refits or re-factorises
from scratch when data is added, O(m³) per step. On the mission's hot path observations
arrive one by one and the prediction points (the grid cells) never change, so keeping

    L   lower Cholesky factor of K_XX + diag(noise)          (m, m)
    V   = L⁻¹ K_X*  (the whitened cross-covariance)           (m, n)
    w   = L⁻¹ (y - μ₀)                                        (m,)

makes each new observation a rank-one change: one triangular solve (O(m²)) and one
O(m·n) product, after which the posterior mean μ* = μ₀ + Vᵀw and variance
σ*² = k** - colsum(V²) each change by one new row of V (Rasmussen & Williams, Alg. 2.1,
written incrementally).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_triangular

from aslap.errors import NumericalError
from aslap.gp.kernels import RBF, KernelAgainst

Array = NDArray[np.float64]

# Smallest admissible pivot d² relative to the prior variance. Below it the new
# observation adds no information the factor can represent (an exact duplicate of a
# noise-free observation); the noise is raised by escalating jitter instead.
PIVOT_FLOOR = 1e-12
_JITTERS = (1e-10, 1e-8, 1e-6)
_SMALL = 8  # blocks up to this size are factorised and solved by hand


class KernelRows:
    """Rows k(points[j], points) of one kernel between fixed points, computed once.

    Up to ``full_below`` points the whole matrix is computed on first use (one
    vectorised call; 455 cells: 1.6 MB); beyond, rows are computed and kept one by one.
    Share one instance between every GP over the same kernel and points (e.g. all
    missions on one grid).
    """

    def __init__(self, kernel: RBF, points: Array, full_below: int = 4096):
        self.kernel = kernel
        self.points = np.asarray(points, dtype=np.float64)
        self.full_below = full_below
        self._full: Array | None = None
        self._clear()

    def _clear(self) -> None:
        """No rows kept yet (large grids): row ``_slot[j]`` of ``_kept`` is cell j's."""
        self._slot = np.full(len(self.points), -1, dtype=np.int64)
        self._kept = np.empty((0, len(self.points)))
        self._n_kept = 0
        self._against: KernelAgainst | None = None

    def __getstate__(self) -> dict:
        # Caches are rebuilt where they are used (e.g. in each worker process).
        state = self.__dict__.copy()
        state["_full"] = None
        state |= {"_slot": None, "_kept": None, "_n_kept": 0, "_against": None}
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._clear()

    @property
    def n_kept(self) -> int:
        """Rows computed and kept so far (large grids; each computed once)."""
        return self._n_kept

    def between(self, a: NDArray[np.int64], b: NDArray[np.int64]) -> Array:
        """k(points[a], points[b]) for index arrays a (…, k_a) and b (…, k_b) with the
        same leading shape: (…, k_a, k_b)."""
        if len(self.points) <= self.full_below:
            self.rows(a.reshape(-1)[:0])  # make sure the full matrix exists
            return self._full[a[..., :, None], b[..., None, :]]
        pa, pb = self.points[a], self.points[b]
        d2 = ((pa[..., :, None, :] - pb[..., None, :, :]) / self.kernel.length_scale) ** 2
        return self.kernel.amplitude * np.exp(-0.5 * d2.sum(axis=-1))

    def rows(self, cells: NDArray[np.int64]) -> Array:
        """k(points[cells], points), shape (len(cells), n)."""
        if len(self.points) <= self.full_below:
            if self._full is None:
                self._full = self.kernel(self.points, self.points)
            return self._full[cells]
        cells = np.asarray(cells, dtype=np.int64)
        new = np.unique(cells[self._slot[cells] < 0])
        if len(new):
            if self._against is None:
                self._against = self.kernel.against(self.points)
            need = self._n_kept + len(new)
            if need > len(self._kept):  # room by doubling, the kept rows carried over
                grown = np.empty((max(need, 2 * len(self._kept)), len(self.points)))
                grown[: self._n_kept] = self._kept[: self._n_kept]
                self._kept = grown
            for j in new.tolist():
                # One row per call, as k(points[j], points): a row's bits do not depend
                # on which other rows are asked for with it.
                self._kept[self._n_kept] = self._against(self.points[j : j + 1])[0]
                self._slot[j] = self._n_kept
                self._n_kept += 1
        return self._kept[self._slot[cells]]


class IncrementalGP:
    """Posterior of one scalar field at fixed points, conditioned incrementally.

    Parameters
    ----------
    kernel : RBF
        Covariance of the field (fixed: "known" spatial kernel).
    points : ndarray of shape (n, d)
        Prediction points, e.g. the centres of the n water cells.
    prior_mean : float
        Constant prior mean μ₀.
    capacity : int
        Initial number of observation slots; grows by doubling.
    kernel_rows : KernelRows, optional
        Kernel rows between the points, shared by every GP over the same kernel and
        points (default: a private one).
    """

    def __init__(
        self,
        kernel: RBF,
        points: Array,
        prior_mean: float = 0.0,
        capacity: int = 64,
        kernel_rows: KernelRows | None = None,
    ):
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2:
            raise ValueError(f"points must have shape (n, d), got {points.shape}")
        self.kernel = kernel
        self.points = points
        self.prior_mean = float(prior_mean)
        n, d = points.shape
        cap = max(int(capacity), 1)
        self._L = np.zeros((cap, cap))
        self._V = np.zeros((cap, n))
        self._w = np.zeros(cap)
        self._X = np.zeros((cap, d))
        self._y = np.zeros(cap)
        self._noise = np.zeros(cap)
        self._m = 0
        self.mean = np.full(n, self.prior_mean)
        self._prior_var = kernel.diag(points).astype(np.float64)
        self.var = self._prior_var.copy()
        self._rows = KernelRows(kernel, points) if kernel_rows is None else kernel_rows

    # ------------------------------------------------------------------ state
    @property
    def n_observations(self) -> int:
        return self._m

    @property
    def observations(self) -> tuple[Array, Array, Array]:
        """(X of shape (m, d), y of shape (m,), noise variances of shape (m,)), copies."""
        m = self._m
        return self._X[:m].copy(), self._y[:m].copy(), self._noise[:m].copy()

    def copy(self) -> IncrementalGP:
        """An independent copy: conditioning it leaves this one untouched."""
        new = object.__new__(IncrementalGP)
        new.kernel, new.points, new.prior_mean = self.kernel, self.points, self.prior_mean
        new._prior_var, new._rows = self._prior_var, self._rows  # read-only, shared
        for name in ("_L", "_V", "_w", "_X", "_y", "_noise", "mean", "var"):
            setattr(new, name, getattr(self, name).copy())
        new._m = self._m
        return new

    def condition(self, x: Array, y: float, noise: float) -> IncrementalGP:
        """A new posterior with one more observation; this one is unchanged."""
        new = self.copy()
        new.add(x, y, noise)
        return new

    def _grow(self) -> None:
        cap = self._L.shape[0]
        new = 2 * cap
        L = np.zeros((new, new))
        L[:cap, :cap] = self._L
        self._L = L
        for name in ("_V", "_X"):
            old = getattr(self, name)
            arr = np.zeros((new, old.shape[1]))
            arr[:cap] = old
            setattr(self, name, arr)
        for name in ("_w", "_y", "_noise"):
            old = getattr(self, name)
            arr = np.zeros(new)
            arr[:cap] = old
            setattr(self, name, arr)

    # ------------------------------------------------------------------ update
    def add(self, x: Array, y: float, noise: float) -> None:
        """Condition on one observation ``y = f(x) + ε``, ``ε ~ N(0, noise)``, in place.

        Parameters
        ----------
        x : ndarray of shape (d,)
            Where the observation was taken (anywhere).
        y : float
            Observed value.
        noise : float
            Variance of this observation's noise (≥ 0): the sensor's for a reading, the
            correlation model's predicted variance for a pseudo-observation.
        """
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        m = self._m
        kxx = float(self.kernel.diag(x[None, :])[0])
        k_star = self.kernel(x[None, :], self.points)[0]
        if m:
            k_xX = self.kernel(x[None, :], self._X[:m])[0]
            # Alg 2.1 line 2, one new row of L: L⁻¹ k(X, x).
            row = solve_triangular(self._L[:m, :m], k_xX, lower=True, check_finite=False)
            d2 = kxx + noise - row @ row
        else:
            row = np.zeros(0)
            d2 = kxx + noise
        self._append(x, y, noise, row, d2, kxx, k_star)

    def add_at(self, j: int, y: float, noise: float) -> None:
        """Like :meth:`add`, for an observation at prediction point ``points[j]``.

        No triangular solve is needed: the new row of L is L⁻¹ k(X, x_j), which is
        column j of V, and the new pivot d² = k(x_j, x_j) + noise − |V[:, j]|² is the
        posterior variance at j plus the noise. The kernel row k(x_j, ·) is cached per
        point. Cost: one O(m·n) product.
        """
        m = self._m
        kxx = float(self._prior_var[j])
        row = self._V[:m, j].copy()
        d2 = float(self.var[j]) + noise
        self._append(self.points[j], y, noise, row, d2, kxx, self._row(j))

    def add_many_at(self, cells: NDArray[np.int64], y: Array, noise: Array) -> None:
        """Condition on k observations at prediction points ``points[cells]`` at once.

        The same posterior as k calls of :meth:`add_at`, as one block update: the k new
        rows of L are [V[:, cells]ᵀ, L₂₂] with L₂₂ the Cholesky factor of the posterior
        covariance at the cells plus their noise, and the k new rows of V are
        L₂₂⁻¹ (K(cells, ·) − V[:, cells]ᵀ V), one (k × m)(m × n) product, so V is read once
        per batch instead of once per observation.
        """
        cells = np.asarray(cells, dtype=np.int64).reshape(-1)
        y = np.asarray(y, dtype=np.float64).reshape(-1)
        noise = np.asarray(noise, dtype=np.float64).reshape(-1)
        k = len(cells)
        if k == 1:
            self.add_at(int(cells[0]), float(y[0]), float(noise[0]))
            return
        if not (len(y) == k and len(noise) == k):
            raise ValueError("cells, y and noise must have the same length")
        if not (np.isfinite(y).all() and np.isfinite(noise).all() and (noise >= 0).all()):
            raise NumericalError(
                f"observations must be finite with noise ≥ 0, got y={y}, noise={noise}"
            )
        while self._m + k > self._L.shape[0]:
            self._grow()
        m = self._m
        Kc = self._rows.rows(cells)  # (k, n), a copy
        Vc = self._V[:m, cells]  # (m, k)
        A = Kc[:, cells] - Vc.T @ Vc  # posterior covariance at the cells
        kxx = self._prior_var[cells]
        L22, noise = cholesky_with_jitter(A, noise, kxx, m, self.points[cells])
        r = y - self.prior_mean - Vc.T @ self._w[:m]
        B = Kc
        B -= Vc.T @ self._V[:m]  # (k, n): posterior cross-covariances
        # Forward substitution, row by row (k is the team's size: a few rows, where a
        # library triangular solve's call overhead would dominate).
        Vnew = self._V[m : m + k]
        wnew = self._w[m : m + k]
        if k > _SMALL:
            Vnew[:] = solve_triangular(L22, B, lower=True, check_finite=False)
            wnew[:] = solve_triangular(L22, r, lower=True, check_finite=False)
        for i in range(k if k <= _SMALL else 0):
            if i:
                Vnew[i] = (B[i] - L22[i, :i] @ Vnew[:i]) / L22[i, i]
                wnew[i] = (r[i] - L22[i, :i] @ wnew[:i]) / L22[i, i]
            else:
                Vnew[0] = B[0] / L22[0, 0]
                wnew[0] = r[0] / L22[0, 0]
        self._L[m : m + k, :m] = Vc.T
        self._L[m : m + k, m : m + k] = L22
        self._X[m : m + k] = self.points[cells]
        self._y[m : m + k] = y
        self._noise[m : m + k] = noise
        self._m = m + k
        self.mean += wnew @ Vnew
        self.var -= np.einsum("kn,kn->n", Vnew, Vnew)
        np.maximum(self.var, 0.0, out=self.var)

    def _row(self, j: int) -> Array:
        """k(points[j], points)."""
        return self._rows.rows(np.array([j]))[0]

    def _append(
        self, x: Array, y: float, noise: float, row: Array, d2: float, kxx: float, k_star: Array
    ) -> None:
        if not (np.isfinite(y) and np.isfinite(noise) and noise >= 0):
            raise NumericalError(
                f"observation must be finite with noise ≥ 0, got y={y}, noise={noise}"
            )
        if self._m == self._L.shape[0]:
            self._grow()
        m = self._m
        if d2 <= PIVOT_FLOOR * kxx:
            for jitter in _JITTERS:
                if d2 + jitter * kxx > PIVOT_FLOOR * kxx:
                    d2 += jitter * kxx
                    noise = noise + jitter * kxx
                    break
            else:
                raise NumericalError(
                    f"covariance is not positive definite at observation {m} (x={list(x)}) "
                    f"even with jitter {_JITTERS[-1]:g}·prior variance"
                )
        d = np.sqrt(d2)
        self._L[m, :m] = row
        self._L[m, m] = d
        v = (k_star - row @ self._V[:m]) / d
        wm = (y - self.prior_mean - row @ self._w[:m]) / d
        self._V[m] = v
        self._w[m] = wm
        self._X[m] = x
        self._y[m] = y
        self._noise[m] = noise
        self._m = m + 1
        # μ* = μ₀ + Vᵀw and σ*² = k** − Σ V²: each gains one term.
        self.mean += v * wm
        self.var -= v * v
        # Round-off can push a fully explained variance a hair below zero.
        np.maximum(self.var, 0.0, out=self.var)


def cholesky_with_jitter(
    A: Array, noise: Array, kxx: Array, m: int, x: Array
) -> tuple[Array, Array]:
    """Lower Cholesky factor of A + diag(noise), raising the noise by escalating jitter
    (relative to the prior variances ``kxx``) while a pivot falls below the floor.

    By hand (k is a few observations): the same arithmetic as LAPACK's, without its
    call overhead, and with the pivot test the single-observation update applies.
    """
    k = len(A)
    for jitter in (0.0, *_JITTERS):
        noisy = noise + jitter * kxx
        if k > _SMALL:
            try:
                L = np.linalg.cholesky(A + np.diag(noisy))
            except np.linalg.LinAlgError:
                continue
            if (np.diag(L) ** 2 > PIVOT_FLOOR * kxx).all():
                return L, noisy
            continue
        # Python floats: for a handful of entries faster than any array call.
        a, nz, floor = A.tolist(), noisy.tolist(), (PIVOT_FLOOR * kxx).tolist()
        L = [[0.0] * k for _ in range(k)]
        ok = True
        for i in range(k):
            for j in range(i + 1):
                v = a[i][j] - sum(L[i][p] * L[j][p] for p in range(j))
                if i == j:
                    v += nz[i]
                    if v <= floor[i]:
                        ok = False
                        break
                    L[i][i] = math.sqrt(v)
                else:
                    L[i][j] = v / L[j][j]
            if not ok:
                break
        if ok:
            return np.array(L), noisy
    raise NumericalError(
        f"covariance is not positive definite at observations {m}..{m + k - 1} "
        f"(x={x.tolist()}) even with jitter {_JITTERS[-1]:g}·prior variance"
    )

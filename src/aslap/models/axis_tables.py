"""Gaussian expectations of one-dimensional tabulated functions over (μ, ln σ).

For a function u given by its values on a regular axis, ū its piecewise-linear
interpolant (held constant beyond the ends) and Z ~ N(μ, σ²), E[ū(Z)] is an exact sum of
ramps R(d) = d Φ(d/σ) + σ φ(d/σ) (:func:`ramp`), a Toeplitz product on the axis, so it is
tabulated exactly (by FFT) for every μ node and geometrically spaced σ nodes, and read
bilinearly: linear in μ (exact at σ = 0, where the interpolant is linear between nodes)
and in ln σ. :class:`AxisTables` holds that machinery for S axes (fields) at once; the
lattice tables of :mod:`aslap.models.gaussian_tables` and the lattice-free moments of
:mod:`aslap.models.separable` are built on it.

No library does this for us (it is specific to Gaussian inputs and tabulated
functions), hence by hand.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy import fft as sp_fft
from scipy import sparse
from scipy.special import ndtr

from aslap.models.propagation import hat_expectations

Array = NDArray[np.float64]

_SQRT_2PI = np.sqrt(2.0 * np.pi)


def ramp_coefficients(u: Array, step: float) -> tuple[Array, Array]:
    """Write the interpolant of node values ``u`` (L, c), constant beyond the ends, as
    ū(z) = u₀ + Σ_k c_k (z − t_k)₊; returns (u₀ (c,), c (L, c))."""
    c = np.empty_like(u)
    c[0] = (u[1] - u[0]) / step
    c[1:-1] = (u[2:] - 2.0 * u[1:-1] + u[:-2]) / step
    c[-1] = -(u[-1] - u[-2]) / step
    return u[0].copy(), c


def ramp(d: Array, sd: float) -> Array:
    """R(d) = E[(d + σ ε)₊] for ε ~ N(0, 1)."""
    if sd == 0.0:
        return np.maximum(d, 0.0)
    x = d / sd
    return d * ndtr(x) + sd * np.exp(-0.5 * x * x) / _SQRT_2PI


def bilinear_matrix(base: NDArray[np.int64], weights: Array, n_rows: int) -> sparse.csr_array:
    """The reads of k cells as a sparse matrix (k, n_rows): row i has ``weights[i]`` (4,)
    at table rows base[i, 0], base[i, 0] + 1, base[i, 1], base[i, 1] + 1, so that
    ``matrix @ table`` is every cell's weighted sum of its 4 table rows.

    scipy's CSR product does the gather and the weighted sum in one pass over the rows
    read, without the (k, 4, r) copy a fancy index makes (four times faster here).
    """
    k = len(base)
    cols = np.empty((k, 4), dtype=np.int32)  # the tables have far fewer than 2³¹ rows
    cols[:, 0] = base[:, 0]
    cols[:, 1] = base[:, 0] + 1
    cols[:, 2] = base[:, 1]
    cols[:, 3] = base[:, 1] + 1
    indptr = np.arange(0, 4 * k + 1, 4, dtype=np.int32)
    return sparse.csr_array((weights.reshape(-1), cols.reshape(-1), indptr), shape=(k, n_rows))


def slope_weights(weights: Array, log_step: float) -> Array:
    """The weights (k, 4) of the bilinear read's slope in ln σ, from its weights (k, 4):
    (−(1 − t), 1 − t, −t, t) / log_step over (σ node j, j + 1) at μ nodes i, i + 1."""
    lo = weights[:, 0] + weights[:, 1]  # 1 − t
    hi = weights[:, 2] + weights[:, 3]  # t
    return np.stack([-lo, lo, -hi, hi], axis=1) / log_step


class Located(NamedTuple):
    """Where cells read the tables (:meth:`GaussianTables.locate`).

    ``base`` (S, n, 2): first row of the two 2-row windows (σ nodes j, j + 1 at μ nodes
    i and i + 1); ``weights`` (S·n, 1, 4), their bilinear weights; ``direct``: None, or
    (mask (S, n), means, standard deviations) of the cells beyond the tabulated σ;
    ``below`` (S, n): σ at or below the smallest tabulated σ (read as that one, so the
    tables are flat in σ there).
    """

    base: Array
    weights: Array
    direct: tuple[Array, Array, Array] | None
    below: NDArray[np.bool_]

    def take(self, cells: NDArray[np.int64]) -> Located:
        """The same for a subset of the cells."""
        S, n, _ = self.base.shape
        weights = self.weights.reshape(S, n, 1, 4)[:, cells].reshape(-1, 1, 4)
        direct = None
        if self.direct is not None:
            mask, mean, sd = self.direct
            if mask[:, cells].any():
                direct = (mask[:, cells], mean[:, cells], sd[:, cells])
        return Located(self.base[:, cells], weights, direct, self.below[:, cells])


class AxisTables:
    """The one-dimensional machinery: per field s, E[u(Z_s)] of functions u given by their
    values on the axis's regular nodes, tabulated over (μ, ln σ) and read bilinearly.

    Parameters
    ----------
    axes : list of ndarray
        The nodes of each of the S axes (regularly spaced, the same number on every
        axis); also the μ nodes of the lookup tables. Means beyond them are read at the
        end nodes.
    sd_max : ndarray of shape (S,)
        Largest standard deviation per field tabulated (e.g. the field's prior); cells
        with a larger one are computed directly (:func:`hat_expectations`), slowly.
    log_step : float
        Spacing of the σ nodes in log σ.
    """

    BLOCK = 64  # columns tabulated at a time

    def __init__(self, axes: list[Array], sd_max: Array, log_step: float = 0.06):
        S = len(axes)
        L = len(axes[0])
        if any(len(a) != L for a in axes) or L < 3:
            raise ValueError("GaussianTables needs the same number (≥ 3) of nodes per axis")
        self.n_inputs = S
        self.n_nodes = L
        self.low = np.array([a[0] for a in axes], dtype=np.float64)
        self.step = np.array([a[1] - a[0] for a in axes], dtype=np.float64)
        sd_max = np.broadcast_to(np.asarray(sd_max, dtype=np.float64), (S,))
        # σ nodes lo·exp(log_step·k), k = 0 … K−1, up to one beyond sd_max. Below lo, σ is
        # read as lo: the interpolant's expectation then differs from its σ = 0 value by
        # at most 0.4·lo·(largest slope change at a node), lo being half a lattice step.
        self.sd_lo = self.step / 2.0
        self.log_step = float(log_step)
        self.n_sd = np.array(
            [
                int(np.ceil(np.log(max(sd_max[s], self.sd_lo[s]) / self.sd_lo[s]) / log_step)) + 2
                for s in range(S)
            ],
            dtype=np.int64,
        )
        # Field s's rows start at offset[s]; row offset[s] + i·K_s + k holds μ node i,
        # σ node k.
        self._offset = np.concatenate([[0], np.cumsum(L * self.n_sd)[:-1]]).astype(np.int64)
        col = (S, 1)  # per-field constants, broadcast over a field's row of cells
        self._mu_scale = (1.0 / self.step).reshape(col)
        self._mu_shift = (-self.low / self.step).reshape(col)
        self._sd_lo_col = self.sd_lo.reshape(col)
        self._sd_shift = (-np.log(self.sd_lo) / self.log_step).reshape(col)
        self._x_max = (self.n_sd - 1.0).reshape(col)
        self._j_max = (self.n_sd - 2).reshape(col)
        self._n_sd_col = self.n_sd.reshape(col)
        self._offset_col = self._offset.reshape(col)

    def tabulate(self, s: int, U: Array, q: int = 1) -> Array:
        """E[ū(Z_s)] of the functions with values U (L', c) on every q-th node of axis s,
        at every (μ node, σ node): rows (L·K_s, c), row i·K_s + k for μ node i, σ node k."""
        L, K = self.n_nodes, int(self.n_sd[s])
        sds = self.sd_lo[s] * np.exp(self.log_step * np.arange(K))
        d = np.arange(-(L - 1), L) * self.step[s]  # differences between fine nodes
        u0, c = ramp_coefficients(U, q * self.step[s])
        # F(t_i, σ) = u₀ + Σ_k c_k R(t_i − t_{qk}; σ): a convolution of the ramp with the
        # coefficients placed every q fine nodes, done by FFT for all σ at once, BLOCK
        # columns at a time (the work arrays are (K, 3L, BLOCK)).
        R = np.stack([ramp(d, sd) for sd in sds])  # (K, 2L − 1)
        size = sp_fft.next_fast_len(3 * L - 2, real=True)
        ramps = sp_fft.rfft(R, size, axis=1)[:, :, None]
        F = np.empty((L, K, U.shape[1]))
        for a in range(0, U.shape[1], self.BLOCK):
            b = min(a + self.BLOCK, U.shape[1])
            spikes = np.zeros((L, b - a))
            spikes[::q] = c[:, a:b]
            full = sp_fft.irfft(
                ramps * sp_fft.rfft(spikes, size, axis=0)[None], size, axis=1
            )  # (K, size, b − a): the linear convolution in its first 3L − 2 entries
            F[:, :, a:b] = u0[a:b] + full[:, L - 1 : 2 * L - 1].transpose(1, 0, 2)
        return F.reshape(L * K, -1)

    def locate(self, mean: Array, sd: Array) -> Located:
        """Where n cells read the tables, shared by every table.

        ``mean`` and ``sd`` have shape (S, n) (one row per field). Written for few numpy
        calls over contiguous arrays (it runs at every step on every cell). Cells whose σ
        exceeds the tables are flagged for the direct computation.
        """
        L = self.n_nodes
        u = mean * self._mu_scale
        u += self._mu_shift
        np.clip(u, 0.0, L - 1.0, out=u)
        i = u.astype(np.int64)
        np.minimum(i, L - 2, out=i)
        t = u - i
        # x = log(σ / lo) / log_step, clamped to [0, K − 1]: σ nodes j and j + 1.
        below = sd <= self._sd_lo_col
        x = np.log(np.maximum(sd, self._sd_lo_col))
        x *= 1.0 / self.log_step
        x += self._sd_shift
        beyond = x > self._x_max
        np.minimum(x, self._x_max, out=x)
        j = x.astype(np.int64)
        np.minimum(j, self._j_max, out=j)
        tau = x - j
        base = np.empty(mean.shape + (2,), dtype=np.int64)
        i *= self._n_sd_col
        i += j
        i += self._offset_col
        base[..., 0] = i
        np.add(i, self._n_sd_col, out=base[..., 1])
        # Bilinear weights: (1 − t, t) over μ nodes i, i + 1, (1 − τ, τ) over σ nodes j, j + 1.
        weights = np.empty(mean.shape + (2, 2))
        np.multiply(t, tau, out=weights[..., 1, 1])
        np.subtract(t, weights[..., 1, 1], out=weights[..., 1, 0])
        np.subtract(tau, weights[..., 1, 1], out=weights[..., 0, 1])
        np.subtract(1.0 - t, weights[..., 0, 1], out=weights[..., 0, 0])
        direct = (beyond, mean, sd) if beyond.any() else None
        return Located(base, weights.reshape(-1, 1, 4), direct, below)

    def field_rows(self, s: int, table: Array, nodes: Array, where: Located) -> Array:
        """:meth:`tabulate`'s functions of field s (``table``; their node values
        ``nodes`` (L', c) for the direct path) at the located cells: (n, c)."""
        F = np.einsum(
            "nk,nkr->nr", self._field_weights(s, where), self._field_gather(s, table, where)
        )
        if where.direct is not None:
            beyond, mean, sd = where.direct
            k = np.flatnonzero(beyond[s])
            if len(k):
                top = self.low[s] + self.step[s] * (self.n_nodes - 1)
                grid = np.linspace(self.low[s], top, len(nodes))
                F[k] = hat_expectations(mean[s, k], sd[s, k], grid) @ nodes
        return F

    def field_slopes(self, s: int, table: Array, where: Located) -> Array:
        """∂/∂ ln σ of :meth:`field_rows` (the interpolant's slope in ln σ; 0 where the
        tables are flat in σ or exceeded): (n, c)."""
        w = self._field_weights(s, where)
        lo, hi = w[:, 0] + w[:, 1], w[:, 2] + w[:, 3]  # 1 − t and t, over μ nodes i, i + 1
        dw = np.stack([-lo, lo, -hi, hi], axis=1) / self.log_step
        dF = np.einsum("nk,nkr->nr", dw, self._field_gather(s, table, where))
        flat = where.below[s] if where.direct is None else where.below[s] | where.direct[0][s]
        dF[flat] = 0.0
        return dF

    def _field_weights(self, s: int, where: Located) -> Array:
        S, n, _ = where.base.shape
        return where.weights.reshape(S, n, 4)[s]

    def _field_gather(self, s: int, table: Array, where: Located) -> Array:
        """The 4 rows around each located cell of field s in its own table: (n, 4, c)."""
        base = where.base[s] - self._offset[s]
        return row_pairs(table)[base.reshape(-1)].reshape(base.shape[0], 4, -1)


def row_pairs(T: Array) -> Array:
    """Read-only view of 2 consecutive rows starting at every row: (rows − 1, 2, r)."""
    rows, r = T.shape
    return np.lib.stride_tricks.as_strided(
        T,
        shape=(rows - 1, 2, r),
        strides=(T.strides[0], T.strides[0], T.strides[1]),
        writeable=False,
    )

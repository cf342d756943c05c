"""Multilinear interpolation on regular lattices: the hot path's tabulated models."""

from __future__ import annotations

from itertools import product

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


class Lattice:
    """Values tabulated on a regular lattice, interpolated multilinearly.

    By hand rather than scipy's ``RegularGridInterpolator``, which re-validates and
    searches its axes on every call: on the hot path the lattice is regular, so the cell
    of each input is one division, and the values at the 2^S corners of every lattice
    cell are stored side by side so one gather fetches them all.

    Parameters
    ----------
    values : ndarray of shape (size,)*S + (c,)
        Values at the nodes; c channels interpolated together.
    low, high : ndarray of shape (S,)
        First and last node on each axis. Inputs beyond are clamped to the edge.
    """

    def __init__(self, values: Array, low: Array, high: Array):
        values = np.asarray(values, dtype=np.float64)
        self.low = np.asarray(low, dtype=np.float64).reshape(-1)
        S = len(self.low)
        size = values.shape[0]
        if values.shape[:S] != (size,) * S or values.ndim != S + 1 or size < 2:
            raise ValueError(f"values must have shape (size,)*{S} + (c,), got {values.shape}")
        self.size = size
        self.step = (np.asarray(high, dtype=np.float64).reshape(-1) - self.low) / (size - 1)
        corners = [
            values[tuple(slice(c, size - 1 + c) for c in corner)]
            for corner in product((0, 1), repeat=S)
        ]
        # corners[b, j] holds, for channel j, the values at corner b (C order of the
        # offsets) of every lattice cell: contiguous 1-D arrays, gathered with np.take.
        c = values.shape[-1]
        self.corners = np.stack([v.reshape(-1, c).T for v in corners])  # (2^S, c, cells)
        self.offsets = list(product((0, 1), repeat=S))
        self.strides = (size - 1) ** np.arange(S - 1, -1, -1)

    def __call__(self, Z: Array) -> Array:
        """Interpolated values at inputs ``Z`` of shape (k, S): shape (c, k).

        Work is done column by column (inner loops over k, not over S), which is why a
        Fortran-ordered ``Z`` (contiguous columns) is fastest.
        """
        Z = np.asarray(Z, dtype=np.float64)
        k, S = Z.shape
        cell = np.zeros(k, dtype=np.int64)
        lo, hi = [], []
        for s in range(S):
            u = (Z[:, s] - self.low[s]) * (1.0 / self.step[s])
            np.clip(u, 0.0, self.size - 1.0, out=u)
            i = u.astype(np.int64)
            np.minimum(i, self.size - 2, out=i)
            cell += i * int(self.strides[s])
            t = u - i
            hi.append(t)
            lo.append(1.0 - t)
        out = np.zeros((self.corners.shape[1], k))
        for b, corner in enumerate(self.offsets):
            w = hi[0] if corner[0] else lo[0]
            for s in range(1, S):
                w = w * (hi[s] if corner[s] else lo[s])
            for j in range(out.shape[0]):
                out[j] += w * np.take(self.corners[b, j], cell)
        return out

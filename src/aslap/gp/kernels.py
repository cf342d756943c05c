"""Stationary covariance kernels, vectorised once.

A kernel maps two point sets to their covariance matrix. Only the squared exponential is
needed by the paper; the class keeps its hyperparameters explicit so a fitted
scikit-learn kernel can be turned into one (see :mod:`aslap.gp.fit`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RBF:
    """Squared-exponential kernel ``k(a, b) = amplitude · exp(-|a - b|² / (2 ℓ²))``.

    Parameters
    ----------
    amplitude : float
        Prior variance σ_f² (units of the field squared).
    length_scale : float or ndarray of shape (d,)
        ℓ, one per input dimension (ARD) or a scalar shared by all.
    """

    amplitude: float
    length_scale: float | tuple[float, ...]

    def __post_init__(self) -> None:
        ls = np.atleast_1d(np.asarray(self.length_scale, dtype=np.float64))
        if not (self.amplitude > 0 and np.isfinite(self.amplitude)):
            raise ValueError(f"kernel amplitude must be positive and finite, got {self.amplitude}")
        if not np.all((ls > 0) & np.isfinite(ls)):
            raise ValueError(f"kernel length scales must be positive and finite, got {ls}")

    def _scaled(self, x: Array, shift: Array | float = 0.0) -> Array:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 1:
            x = x[None, :]
        return (x - shift) / np.asarray(self.length_scale, dtype=np.float64)

    def __call__(self, a: Array, b: Array) -> Array:
        """Covariance matrix of shape (len(a), len(b)) for points of shape (·, d)."""
        b = np.asarray(b, dtype=np.float64)
        # Distances are translation invariant; centring on b's mean keeps |a|², |b|² of the
        # order of the extent (UTM northings are ~5e6 m), avoiding cancellation below.
        shift = b.reshape(-1, b.shape[-1]).mean(axis=0)
        sa, sb = self._scaled(a, shift), self._scaled(b, shift)
        # |a-b|² = |a|² + |b|² - 2 a·b, clipped: round-off can make it slightly negative.
        # In place: for the ground truth's thousands of points the passes over memory,
        # not the arithmetic, are the cost.
        d2 = sa @ sb.T
        d2 *= -2.0
        d2 += (sa * sa).sum(1)[:, None]
        d2 += (sb * sb).sum(1)[None, :]
        np.maximum(d2, 0.0, out=d2)
        d2 *= -0.5
        np.exp(d2, out=d2)
        d2 *= self.amplitude
        return d2

    def against(self, b: Array) -> KernelAgainst:
        """k(·, b) for many calls against the same points b: what :meth:`__call__`
        computes from b alone (its centre, scaled points and their squared norms) done
        once, so that each call costs its product and exponential only; the same
        operations, so the same bits as ``self(a, b)``."""
        return KernelAgainst(self, b)

    def diag(self, a: Array) -> Array:
        """Prior variances k(a_i, a_i), shape (len(a),)."""
        return np.full(self._scaled(a).shape[0], self.amplitude)


class KernelAgainst:
    """An RBF kernel against fixed points b, their share of :meth:`RBF.__call__`
    computed once (see :meth:`RBF.against`)."""

    def __init__(self, kernel: RBF, b: Array):
        b = np.asarray(b, dtype=np.float64)
        self.kernel = kernel
        self.shift = b.reshape(-1, b.shape[-1]).mean(axis=0)
        self.sb = kernel._scaled(b, self.shift)
        self.sbT = self.sb.T
        self.norms = (self.sb * self.sb).sum(1)[None, :]

    def __call__(self, a: Array) -> Array:
        """k(a, b), shape (len(a), len(b)), bit for bit ``kernel(a, b)``."""
        sa = self.kernel._scaled(a, self.shift)
        d2 = sa @ self.sbT
        d2 *= -2.0
        d2 += (sa * sa).sum(1)[:, None]
        d2 += self.norms
        np.maximum(d2, 0.0, out=d2)
        d2 *= -0.5
        np.exp(d2, out=d2)
        d2 *= self.kernel.amplitude
        return d2

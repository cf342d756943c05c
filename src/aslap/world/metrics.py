"""Metrics of a latent belief against the latent truth (normalised units)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def mse(truth: Array, estimate: Array) -> float:
    """Mean squared error over all water cells (the paper's Eq. 3), shapes (n,)."""
    truth = np.asarray(truth, dtype=np.float64)
    estimate = np.asarray(estimate, dtype=np.float64)
    if truth.shape != estimate.shape or truth.ndim != 1:
        raise ValueError(
            f"truth and estimate must both have shape (n,), got {truth.shape}, {estimate.shape}"
        )
    return float(np.mean((truth - estimate) ** 2))


def mse_per_row(truth: Array, estimates: Array) -> Array:
    """:func:`mse` of every row of ``estimates`` (k, n) against ``truth`` (n,): (k,)."""
    truth = np.asarray(truth, dtype=np.float64)
    estimates = np.asarray(estimates, dtype=np.float64)
    if truth.ndim != 1 or estimates.ndim != 2 or estimates.shape[1] != truth.shape[0]:
        raise ValueError(
            f"estimates must have shape (k, {truth.shape[0]}) for truth of shape (n,), "
            f"got {estimates.shape}"
        )
    return np.mean((estimates - truth) ** 2, axis=1)


def calibration(truth: Array, mean: Array, var: Array) -> tuple[Array, Array]:
    """How honest φ̂'s uncertainty is, per row of ``mean`` and ``var`` (k, n) against
    ``truth`` (n,): the fraction of cells whose truth lies within mean ± 1.96 sd (95 %
    coverage; 0.95 for a calibrated Gaussian belief) and the mean standardised squared
    error (truth − mean)² / var (1 when calibrated). Both of shape (k,)."""
    truth = np.asarray(truth, dtype=np.float64)
    mean = np.asarray(mean, dtype=np.float64)
    var = np.asarray(var, dtype=np.float64)
    if mean.shape != var.shape or mean.ndim != 2 or mean.shape[1] != truth.shape[0]:
        raise ValueError(
            f"mean and var must have shape (k, {truth.shape[0]}), got {mean.shape}, {var.shape}"
        )
    err2 = (mean - truth) ** 2
    return (err2 <= 1.96**2 * var).mean(axis=1), (err2 / var).mean(axis=1)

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


#: Level-set metrics (goal.csv), in their column order.
LEVEL_METRICS = ("misclassified_share", "uncertain_share", "brier")
#: Extreme metrics (goal.csv): metres from the estimated to the true location, and the
#: value given up there, in the latent's own units.
EXTREME_METRICS = ("location_error_m", "regret")
#: p ≥ CONFIDENT (or ≤ 1 − CONFIDENT) is confidently in (or out of) the level set.
CONFIDENT = 0.95
#: Bins of the reliability table of p (deciles of p's range).
RELIABILITY_BINS = 10


def level_set_metrics(event: NDArray[np.bool_], p: Array) -> Array:
    """How well p (k, n), each mission's probability of the event at every cell, maps
    the true event (n,): per row the share of cells misclassified at p = 0.5, the share
    still uncertain (1 − CONFIDENT < p < CONFIDENT) and the Brier score. (3, k)."""
    event = np.asarray(event, dtype=bool)
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != event.shape[0]:
        raise ValueError(f"p must have shape (k, {event.shape[0]}), got {p.shape}")
    wrong = (p >= 0.5) != event
    unsure = (p > 1.0 - CONFIDENT) & (p < CONFIDENT)
    return np.stack([wrong.mean(axis=1), unsure.mean(axis=1), ((p - event) ** 2).mean(axis=1)])


def reliability_counts(event: NDArray[np.bool_], p: Array) -> Array:
    """The reliability table's sums for p (k, n) against the true event (n,): per row
    and bin of p (RELIABILITY_BINS equal bins of [0, 1], the last closed), the cells in
    it, the sum of their p and how many of them the event holds at: (k, bins, 3)."""
    event = np.asarray(event, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    bins = np.minimum((p * RELIABILITY_BINS).astype(np.int64), RELIABILITY_BINS - 1)
    out = np.zeros((len(p), RELIABILITY_BINS, 3))
    for k in range(len(p)):
        out[k, :, 0] = np.bincount(bins[k], minlength=RELIABILITY_BINS)
        out[k, :, 1] = np.bincount(bins[k], weights=p[k], minlength=RELIABILITY_BINS)
        out[k, :, 2] = np.bincount(bins[k], weights=event, minlength=RELIABILITY_BINS)
    return out


def extreme_metrics(centres: Array, truth: Array, mean: Array, upper: bool) -> Array:
    """Where each row of ``mean`` (k, n) puts the maximum (``upper``) or minimum of the
    latent against ``truth`` (n,) at cell ``centres`` (n, 2) in metres: per row the
    distance from the estimated cell (the mean's extreme) to the true one, and the
    regret, |truth there − truth's extreme| (truth's units). (2, k)."""
    truth = np.asarray(truth, dtype=np.float64)
    mean = np.asarray(mean, dtype=np.float64)
    best = int(np.argmax(truth) if upper else np.argmin(truth))
    est = np.argmax(mean, axis=1) if upper else np.argmin(mean, axis=1)
    dist = np.hypot(*(centres[est] - centres[best]).T)
    return np.stack([dist, np.abs(truth[best] - truth[est])])

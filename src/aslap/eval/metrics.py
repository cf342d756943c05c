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

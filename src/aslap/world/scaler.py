"""One scaler per quantity, fitted on the history and shared by truth and beliefs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MinMaxScaler:
    """Affine map of a quantity onto [0, 1] over its historical range (the paper's
    normalisation). ``scale`` maps physical units to normalised ones."""

    low: float
    high: float

    @classmethod
    def fit(cls, values: Array) -> MinMaxScaler:
        values = np.asarray(values, dtype=np.float64)
        low, high = float(values.min()), float(values.max())
        if not high > low:
            raise ValueError("cannot scale a constant quantity")
        return cls(low, high)

    @property
    def span(self) -> float:
        return self.high - self.low

    def transform(self, values: Array) -> Array:
        return (np.asarray(values, dtype=np.float64) - self.low) / self.span

    def inverse(self, values: Array) -> Array:
        return np.asarray(values, dtype=np.float64) * self.span + self.low

    def inverse_variance(self, var: Array) -> Array:
        """A variance in normalised units back in physical units squared."""
        return np.asarray(var, dtype=np.float64) * self.span**2

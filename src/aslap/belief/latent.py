"""φ̂ for B missions at one step: the latent belief pushed through g, read where needed.

Two views with one interface: :class:`TabulatedLatent` (the default propagation: exact
Gaussian expectations of g's lattice interpolant, looked up) and
:class:`MonteCarloLatent` (the paper's sampling, one full belief per mission).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from aslap.errors import NumericalError
from aslap.models.latent_map import LatentMap
from aslap.models.latent_map import TabulatedLatent as MissionLatent
from aslap.models.propagation import LatentBelief, LatentMoments

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


def gathered(values: Array, cells: IntArray) -> Array:
    """values (B, S, n) at cells (B, M) of each mission: (S, B·M), field-major."""
    B, M = cells.shape
    out = values[np.arange(B)[:, None], :, cells]  # (B, M, S): advanced indices first
    return out.transpose(2, 0, 1).reshape(-1, B * M)


def tabulated_moments(g: LatentMap, mu: Array, sd: Array) -> LatentMoments:
    """φ̂ from Ẑ's means and standard deviations (S, k): arrays of shape (k,)."""
    E = g.expectations_
    where = E.locate(np.ascontiguousarray(mu), np.ascontiguousarray(sd))
    m1, m2, ev = (E.expect(c, where) for c in range(3))
    epi = np.maximum(m2 - m1 * m1, 0.0)
    # v_g never falls below the aleatoric noise (clamped like LatentMap.predict_fast).
    var = np.maximum(ev, g.noise) + epi
    if not np.isfinite(var).all():
        raise NumericalError("the latent belief has non-finite values")
    return LatentMoments(g.model_.mean + m1, var, epi)


class TabulatedLatent:
    """φ̂ of B missions from Ẑ's per-field means and standard deviations (B, S, n)."""

    def __init__(self, g: LatentMap, zmean: Array, zsd: Array):
        self.g, self.zmean, self.zsd = g, zmean, zsd
        self._means: Array | None = None

    def at(self, cells: IntArray) -> LatentMoments:
        """φ̂ at cells (B, M) of each mission: arrays of shape (B, M)."""
        B, M = cells.shape
        out = tabulated_moments(self.g, gathered(self.zmean, cells), gathered(self.zsd, cells))
        return LatentMoments(
            out.mean.reshape(B, M), out.var.reshape(B, M), out.epistemic.reshape(B, M)
        )

    def means(self) -> Array:
        """φ̂'s mean at every cell of every mission, shape (B, n), in one lookup."""
        if self._means is None:
            B, S, n = self.zmean.shape
            E = self.g.expectations_
            mu = self.zmean.transpose(1, 0, 2).reshape(S, B * n)
            sd = self.zsd.transpose(1, 0, 2).reshape(S, B * n)
            self._means = (self.g.model_.mean + E.expect(0, E.locate(mu, sd))).reshape(B, n)
        return self._means

    def mission(self, b: int) -> LatentBelief:
        """Mission b's φ̂ at every cell."""
        return MissionLatent(self.g, self.zmean[b], self.zsd[b], latent_mean=self.means()[b])


class MonteCarloLatent:
    """φ̂ of B missions given as one full (sampled) belief each."""

    def __init__(self, parts: list[LatentMoments]):
        self.parts = parts

    def at(self, cells: IntArray) -> LatentMoments:
        rows = [p.at(c) for p, c in zip(self.parts, cells, strict=True)]
        return LatentMoments(
            *(np.stack([getattr(r, f) for r in rows]) for f in ("mean", "var", "epistemic"))
        )

    def means(self) -> Array:
        return np.stack([p.mean for p in self.parts])

    def mission(self, b: int) -> LatentBelief:
        return self.parts[b]

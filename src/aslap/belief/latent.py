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
    return g.latent_moments(mu, sd)


class TabulatedLatent:
    """φ̂ of B missions from Ẑ's per-field means and standard deviations (B, S, n)."""

    def __init__(self, g: LatentMap, zmean: Array, zsd: Array):
        self.g, self.zmean, self.zsd = g, zmean, zsd
        self._means: Array | None = None
        self._evaluation = None  # g's expectations at every cell (kept for the slopes)
        self._everywhere: LatentMoments | None = None
        self._slopes: Array | None = None

    def at(self, cells: IntArray) -> LatentMoments:
        """φ̂ at cells (B, M) of each mission: arrays of shape (B, M), looked up at those
        cells only, with the arithmetic the planners' choices were made with
        (:meth:`~aslap.models.latent_map.LatentMap.latent_moments`; :meth:`everywhere`
        reads every cell faster, differing by an ulp)."""
        B, M = cells.shape
        out = tabulated_moments(self.g, gathered(self.zmean, cells), gathered(self.zsd, cells))
        return LatentMoments(
            out.mean.reshape(B, M), out.var.reshape(B, M), out.epistemic.reshape(B, M)
        )

    def _flat(self) -> tuple[Array, Array]:
        """Ẑ's means and standard deviations as (S, B·n), mission-major per field."""
        B, S, n = self.zmean.shape
        mu = self.zmean.transpose(1, 0, 2).reshape(S, B * n)
        sd = self.zsd.transpose(1, 0, 2).reshape(S, B * n)
        return np.ascontiguousarray(mu), np.ascontiguousarray(sd)

    def means(self) -> Array:
        """φ̂'s mean at every cell of every mission, shape (B, n), in one lookup."""
        if self._means is None:
            B, S, n = self.zmean.shape
            self._means = (self.g.model_.mean + self.g.expectations_.mean(*self._flat())).reshape(
                B, n
            )
        return self._means

    def everywhere(self) -> LatentMoments:
        """φ̂'s mean and variances at every cell of every mission: arrays (B, n),
        computed once per belief state (the sensor-aware planners and the scoring both read
        them)."""
        if self._everywhere is None:
            B, S, n = self.zmean.shape
            g = self.g
            ev = self._evaluate_everywhere()
            var = np.maximum(ev.aleatoric, g.noise) + ev.epistemic
            if not np.isfinite(var).all():
                raise NumericalError("the latent belief has non-finite values")
            self._means = (g.model_.mean + ev.mean).reshape(B, n)
            self._everywhere = LatentMoments(
                self._means, var.reshape(B, n), ev.epistemic.reshape(B, n)
            )
            for a in (self._means, self._everywhere.var, self._everywhere.epistemic):
                a.flags.writeable = False  # shared by every reader of this state
        return self._everywhere

    def _evaluate_everywhere(self):
        if self._evaluation is None:
            self._evaluation = self.g.expectations_.evaluate(*self._flat())
        return self._evaluation

    def epistemic_slopes(self) -> Array:
        """D_t = ∂ Var[m_g] / ∂ v_t at every cell, for every field t: (B, S, n), means
        held fixed: the derivative of the tabulated expectations (their slope in ln σ
        over 2 v_t), from what φ̂ itself read; 0 where v_t is 0."""
        if self._slopes is None:  # computed once per belief state
            B, S, n = self.zmean.shape
            d_epi = self._evaluate_everywhere().slopes()  # ∂ Var[m_g] / ∂ ln σ_t, (S, B·n)
            var = (self.zsd * self.zsd).transpose(1, 0, 2).reshape(S, B * n)
            with np.errstate(divide="ignore", invalid="ignore"):
                D = np.where(var > 0, d_epi / (2.0 * var), 0.0)
            self._slopes = D.reshape(S, B, n).transpose(1, 0, 2)
            self._slopes.flags.writeable = False  # shared by every reader of this state
        return self._slopes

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

    def everywhere(self) -> LatentMoments:
        return LatentMoments(
            *(np.stack([getattr(p, f) for p in self.parts]) for f in ("mean", "var", "epistemic"))
        )

    def mission(self, b: int) -> LatentBelief:
        return self.parts[b]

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
        # Tables 0 and 1 (m_g − c and its square) at every cell: where, gathered rows,
        # interpolated rows (kept from everywhere() for epistemic_slopes()).
        self._full: tuple | None = None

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

    def everywhere(self) -> LatentMoments:
        """φ̂'s mean and variances at every cell of every mission: arrays (B, n)."""
        B, S, n = self.zmean.shape
        g, E = self.g, self.g.expectations_
        where, G, F = self._tables_everywhere()
        m1, m2, ev = E.contract(0, F[0]), E.contract(1, F[1]), E.expect(2, where)
        epi = np.maximum(m2 - m1 * m1, 0.0)
        var = np.maximum(ev, g.noise) + epi
        if not np.isfinite(var).all():
            raise NumericalError("the latent belief has non-finite values")
        self._means = (g.model_.mean + m1).reshape(B, n)
        return LatentMoments(self._means, var.reshape(B, n), epi.reshape(B, n))

    def _tables_everywhere(self):
        if self._full is None:
            B, S, n = self.zmean.shape
            E = self.g.expectations_
            mu = self.zmean.transpose(1, 0, 2).reshape(S, B * n)
            sd = self.zsd.transpose(1, 0, 2).reshape(S, B * n)
            where = E.locate(np.ascontiguousarray(mu), np.ascontiguousarray(sd))
            G = [E.gather(c, where) for c in (0, 1)]
            self._full = (where, G, [E.interpolate(c, where, G[c]) for c in (0, 1)])
        return self._full

    def epistemic_slopes(self) -> Array:
        """D_t = ∂ Var[m_g] / ∂ v_t at every cell, for every field t: (B, S, n), means
        held fixed: the derivative of the tabulated interpolant (its slope in ln σ over
        2 v_t), from the table rows φ̂ already read here; 0 where v_t is 0."""
        B, S, n = self.zmean.shape
        E = self.g.expectations_
        where, G, F = self._tables_everywhere()
        dm = [E.contract_varied(c, F[c], E.log_sd_slopes(where, G[c])) for c in (0, 1)]
        m1 = E.contract(0, F[0])
        d_epi = dm[1] - 2.0 * m1 * dm[0]  # ∂ Var[m_g] / ∂ ln σ_t, (S, B·n)
        var = (self.zsd * self.zsd).transpose(1, 0, 2).reshape(S, B * n)
        with np.errstate(divide="ignore", invalid="ignore"):
            D = np.where(var > 0, d_epi / (2.0 * var), 0.0)
        return D.reshape(S, B, n).transpose(1, 0, 2)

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

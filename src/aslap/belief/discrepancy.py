"""g's error δ for B missions: the direct latent readings, δ's hyperparameters, and φ̂
corrected by δ.

The latent is φ(x) = g(Z(x)) + δ(x), δ a zero-mean spatial GP of g's error whose prior
comes from the survey's spatially held-out residuals (:mod:`aslap.models.discrepancy`).
δ = s(x)·u(x): u stationary (RBF, variance σ_u², length scale ℓ; the survey's values
as their prior, re-estimated by MAP each time a latent reading arrives), and
s(x)² = 1 + M(x)/σ_δ², M(x) the variance g's own regression has at Ẑ(x) beyond its
white noise: g's uncertainty where it extrapolates, the clearest sign the survey gives
that g may be wrong there. That part of φ̂'s variance belongs to δ, not to an
independent noise: a latent reading where g extrapolates is what corrects it.

With the g-part's variance split as V = E + A (E: Ẑ's uncertainty through g, the
``epistemic`` part; A: g's own, A = min(A, g's noise) + M), its part outside δ is
b(x) = E + max(min(A, g's noise) − o, 0). o = max(g's noise − w, 0) is the share of g's
white noise that δ carries: g was fitted with a white residual that held δ's in-sample
part, and the held-out fit splits it into δ and a white part w. A latent reading y at
cell c conditions δ through r = y − m(c), m the g-part's mean, with noise σ_y² + b(c).
φ̂ has mean m(x) + E[δ(x)] and variance b(x) + Var[δ(x)]; without a latent reading
that is V − o + σ_δ²: as wide as the survey's held-out residual.

The residuals, s and b are taken again from the current g-part every time φ̂ is read, so
a reading keeps correcting g as Ẑ sharpens. This assumes δ independent of Ẑ's error
(docs/decisions.md, "Mission day"). δ's variance is not part of φ̂'s ``epistemic``
variance: observable readings cannot lower it, only latent ones.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from aslap.models.discrepancy import (
    DiscrepancyPrior,
    map_discrepancy,
    posterior,
    variance_fall,
)
from aslap.models.propagation import LatentMoments

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


class Discrepancy:
    """δ of B missions on one grid.

    Parameters
    ----------
    centres : ndarray of shape (n, 2)
        The water cells' centres (metres).
    prior : DiscrepancyPrior
        δ's prior from the survey.
    noise : float
        A latent reading's noise variance (normalised units²).
    batch : int
        B.
    g_noise : float
        g's white-noise variance (its fitted noise).
    """

    def __init__(
        self,
        centres: Array,
        prior: DiscrepancyPrior,
        noise: float,
        batch: int,
        g_noise: float = 0.0,
    ):
        self.centres = np.asarray(centres, dtype=np.float64)
        self.prior, self.noise, self.g_noise = prior, float(noise), float(g_noise)
        self.overlap = max(self.g_noise - prior.white, 0.0)
        self.cells: list[list[int]] = [[] for _ in range(batch)]
        self.values: list[list[float]] = [[] for _ in range(batch)]
        self.hyper: list[tuple[float, float]] = [(prior.variance, prior.length_scale)] * batch
        self._best: dict[int, float] = {}  # per mission: the largest fall over every cell

    @property
    def batch(self) -> int:
        return len(self.cells)

    def count(self, b: int) -> int:
        """Latent readings of mission b so far."""
        return len(self.cells[b])

    def parts(self, b: int, g: LatentMoments) -> tuple[Array, Array]:
        """Mission b's δ scale s² (n,) and the g-part's variance outside δ, b (n,)."""
        E = np.asarray(g.epistemic[b], dtype=np.float64)
        A = np.maximum(np.asarray(g.var[b], dtype=np.float64) - E, 0.0)
        white = np.minimum(A, self.g_noise)
        scale2 = 1.0 + (A - white) / self.prior.variance
        return scale2, E + np.maximum(white - self.overlap, 0.0)

    def readings(self, b: int, g: LatentMoments) -> tuple[Array, Array, Array, Array, Array]:
        """Mission b's readings in u's units against the g-part ``g`` (B, n): positions
        (k, 2), residuals r/s (k,), their noise (σ_y² + b)/s² (k,); and s² and b at
        every cell."""
        cells = np.asarray(self.cells[b], dtype=np.int64)
        y = np.asarray(self.values[b], dtype=np.float64)
        scale2, base = self.parts(b, g)
        s2 = scale2[cells]
        r = (y - g.mean[b, cells]) / np.sqrt(s2)
        return self.centres[cells], r, (self.noise + base[cells]) / s2, scale2, base

    def add(self, b: int, cell: int, value: float, g: LatentMoments) -> None:
        """Mission b reads the latent ``value`` (normalised) at ``cell``; δ's
        hyperparameters are re-estimated from all its readings against ``g`` now."""
        self.cells[b].append(int(cell))
        self.values[b].append(float(value))
        X, r, nu, _, _ = self.readings(b, g)
        self.hyper[b] = map_discrepancy(self.prior, X, r, nu)
        self._best.pop(b, None)

    def correct(self, g: LatentMoments) -> LatentMoments:
        """φ̂ with δ: the g-part ``g`` (B, n) with δ's posterior mean added and its
        variance in place of the share of g's own variance it carries."""
        mean = np.array(g.mean, dtype=np.float64)
        var = np.empty_like(mean)
        for b in range(self.batch):
            dm, dv, base = self.posterior(b, g)
            mean[b] += dm
            var[b] = base + dv
        return LatentMoments(mean, var, np.asarray(g.epistemic))

    def posterior(self, b: int, g: LatentMoments) -> tuple[Array, Array, Array]:
        """δ's posterior mean and variance at every cell for mission b, and the g-part's
        variance outside δ: (n,) each."""
        v, ls = self.hyper[b]
        X, r, nu, scale2, base = self.readings(b, g)
        mu, var = posterior(v, ls, X, r, nu, self.centres)
        return np.sqrt(scale2) * mu, scale2 * var, base

    def value(self, b: int, cells: IntArray, g: LatentMoments) -> Array:
        """The fall of δ's variance summed over every water cell if mission b took one
        more latent reading at each of ``cells`` (c,): (c,)."""
        cells = np.asarray(cells, dtype=np.int64)
        v, ls = self.hyper[b]
        X, _, nu, scale2, base = self.readings(b, g)
        own = (self.noise + base[cells]) / scale2[cells]
        return variance_fall(v, ls, X, nu, self.centres, cells, own, weights=scale2)

    def best_value(self, b: int, g: LatentMoments) -> float:
        """The largest :meth:`value` over every water cell, computed again only when
        mission b's latent readings change (the g-part taken from ``g`` then)."""
        if b not in self._best:
            every = np.arange(len(self.centres), dtype=np.int64)
            self._best[b] = float(self.value(b, every, g).max())
        return self._best[b]

    # ------------------------------------------------------------------ saving it
    def state(self) -> tuple[list, dict[str, Array]]:
        """Each mission's readings and hyperparameters (JSON-able, arrays)."""
        meta = [list(h) for h in self.hyper]
        arrays: dict[str, Array] = {}
        for b in range(self.batch):
            arrays[f"d{b}.cell"] = np.asarray(self.cells[b], dtype=np.int64)
            arrays[f"d{b}.value"] = np.asarray(self.values[b], dtype=np.float64)
        return meta, arrays

    def restore(self, meta: list, arrays: dict[str, Array]) -> None:
        if len(meta) != self.batch:
            raise ValueError("the saved δ has another number of missions")
        self.hyper = [(float(v), float(ls)) for v, ls in meta]
        self.cells = [arrays[f"d{b}.cell"].astype(np.int64).tolist() for b in range(self.batch)]
        self.values = [arrays[f"d{b}.value"].astype(np.float64).tolist() for b in range(self.batch)]
        self._best.clear()

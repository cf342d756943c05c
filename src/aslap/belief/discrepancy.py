"""g's error δ for B missions: the direct latent readings, δ's hyperparameters, and φ̂
corrected by δ.

The latent is φ(x) = g(Z(x)) + δ(x), δ a zero-mean spatial GP of g's error (RBF kernel,
variance σ_δ², length scale ℓ_δ), whose prior comes from the survey's spatially held-out
residuals (:mod:`aslap.models.discrepancy`). A direct reading y of the latent at cell c
conditions δ through the residual r = y − m(c), m(c) = E[g(Ẑ(c))] the belief's g-part,
with noise ν(c) = σ_y² + Var[g(Ẑ(c))]: the latent sensor's own noise plus everything
the g-part does not know at c (g's aleatoric variance and Ẑ's uncertainty pushed through
g). The residuals are taken again from the current g-part every time φ̂ is read, so a
reading keeps correcting g as Ẑ sharpens; δ's hyperparameters are re-estimated (MAP,
the survey's values as the prior) each time a latent reading arrives.

φ̂ then has mean m(x) + E[δ(x)] and variance Var[g(Ẑ(x))] − o + Var[δ(x)], which
assumes δ independent of Ẑ's error (docs/decisions.md, "g's error"). o is the share of
g's own noise variance that δ now carries: g was fitted to the survey with a white
residual, which held δ's in-sample part; the held-out fit of δ splits the residual into
δ and a white part w, so o = max(g's noise − w, 0) is taken out once, and a belief
with δ but no latent reading is as wide as the residual the survey showed (not twice
it). δ's variance is not part of φ̂'s ``epistemic`` variance: observable readings cannot
lower it, only latent ones.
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
    overlap : float
        o, the part of the g-part's variance that δ carries (see above).
    """

    def __init__(
        self,
        centres: Array,
        prior: DiscrepancyPrior,
        noise: float,
        batch: int,
        overlap: float = 0.0,
    ):
        self.centres = np.asarray(centres, dtype=np.float64)
        self.prior, self.noise, self.overlap = prior, float(noise), float(overlap)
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

    def residuals(self, b: int, g: LatentMoments) -> tuple[Array, Array, Array]:
        """Mission b's readings against the g-part ``g`` (B, n): positions (k, 2),
        residuals y − m (k,) and their noise σ_y² + Var[g] (k,)."""
        cells = np.asarray(self.cells[b], dtype=np.int64)
        y = np.asarray(self.values[b], dtype=np.float64)
        return self.centres[cells], y - g.mean[b, cells], self.noise + self._own(g.var[b, cells])

    def _own(self, var: Array) -> Array:
        """The g-part's variance without the share δ carries (never below 0)."""
        return np.maximum(var - self.overlap, 0.0)

    def add(self, b: int, cell: int, value: float, g: LatentMoments) -> None:
        """Mission b reads the latent ``value`` (normalised) at ``cell``; δ's
        hyperparameters are re-estimated from all its readings against ``g`` now."""
        self.cells[b].append(int(cell))
        self.values[b].append(float(value))
        X, r, nu = self.residuals(b, g)
        self.hyper[b] = map_discrepancy(self.prior, X, r, nu)
        self._best.pop(b, None)

    def correct(self, g: LatentMoments) -> LatentMoments:
        """φ̂ with δ: the g-part ``g`` (B, n) plus δ's posterior mean and variance."""
        mean = np.array(g.mean, dtype=np.float64)
        var = self._own(np.asarray(g.var, dtype=np.float64))
        for b in range(self.batch):
            dm, dv = self.posterior(b, g)
            mean[b] += dm
            var[b] += dv
        return LatentMoments(mean, var, np.asarray(g.epistemic))

    def posterior(self, b: int, g: LatentMoments) -> tuple[Array, Array]:
        """δ's posterior mean and variance at every cell for mission b: (n,) each."""
        v, ls = self.hyper[b]
        X, r, nu = self.residuals(b, g)
        return posterior(v, ls, X, r, nu, self.centres)

    def value(self, b: int, cells: IntArray, g: LatentMoments) -> Array:
        """The fall of δ's variance summed over every water cell if mission b took one
        more latent reading at each of ``cells`` (c,): (c,)."""
        cells = np.asarray(cells, dtype=np.int64)
        v, ls = self.hyper[b]
        X, _, nu = self.residuals(b, g)
        own = self.noise + self._own(g.var[b, cells])
        return variance_fall(v, ls, X, nu, self.centres, cells, own)

    def best_value(self, b: int, g: LatentMoments) -> float:
        """The largest :meth:`value` over every water cell, computed again only when
        mission b's latent readings change (Ẑ's part of the noise taken from ``g`` then)."""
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

"""The team's belief: Ẑ, one exact GP per observable field over the water cells, and the
latent belief φ̂ obtained by pushing Ẑ through g.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from aslap.errors import NumericalError
from aslap.gp.incremental import IncrementalGP
from aslap.models.propagation import LatentBelief, LatentMoments, monte_carlo
from aslap.world.scenario import World

Array = NDArray[np.float64]


class TeamBelief:
    """Ẑ and φ̂ for one mission.

    Parameters
    ----------
    world : World
        Supplies the cells, the spatial priors of the S fields and g.
    propagation : {"quadrature", "monte-carlo"}
    quadrature_points : int
        Gauss–Hermite nodes per field.
    mc_samples : int
        Samples per cell for ``"monte-carlo"``.
    """

    def __init__(
        self,
        world: World,
        propagation: str = "quadrature",
        quadrature_points: int = 5,
        mc_samples: int = 64,
    ):
        self.world = world
        self.propagation = propagation
        self.quadrature_points = quadrature_points
        self.mc_samples = mc_samples
        centres = world.grid.centres
        self.fields = [
            IncrementalGP(m.kernel, centres, m.mean, capacity=128, kernel_rows=world.kernel_rows[s])
            for s, m in enumerate(world.spatial)
        ]

    def copy(self) -> TeamBelief:
        """An independent copy, for "what if" planning without touching this belief."""
        new = object.__new__(TeamBelief)
        new.__dict__.update(self.__dict__)
        new.fields = [f.copy() for f in self.fields]
        return new

    def observe(self, field: int, cell: int, value: float, noise: float) -> None:
        """Condition field ``field`` of Ẑ on ``value`` at water cell ``cell``, in place."""
        self.fields[field].add_at(cell, value, noise)

    @property
    def mean(self) -> Array:
        """Ẑ's posterior means, shape (n, S)."""
        return np.stack([f.mean for f in self.fields], axis=1)

    @property
    def var(self) -> Array:
        """Ẑ's posterior variances, shape (n, S)."""
        return np.stack([f.var for f in self.fields], axis=1)

    def latent(self, rng: np.random.Generator | None = None) -> LatentBelief:
        """φ̂ at every cell. ``rng`` is required for Monte Carlo propagation.

        The deterministic propagation returns a lazy view: its values are computed where
        they are read (every cell's mean, the planner's candidates' variances).
        """
        g = self.world.latent_map
        if self.propagation == "quadrature":
            out = g.moments(self.mean, self.var, self.quadrature_points)
        else:
            if rng is None:
                raise ValueError("Monte Carlo propagation needs a numpy.random.Generator")
            out = monte_carlo(self.mean, self.var, g.predict_fast, self.mc_samples, rng)
        if isinstance(out, LatentMoments) and not (
            np.isfinite(out.mean).all() and np.isfinite(out.var).all()
        ):
            raise NumericalError("the latent belief has non-finite values")
        return out

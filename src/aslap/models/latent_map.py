"""g: the learned map from the S normalised observables to the normalised latent value.

A GP regression (squared-exponential ARD kernel plus white noise), fitted offline on the
historical co-located samples by scikit-learn. For an exact input z it predicts a mean
m_g(z) and a variance v_g(z) = aleatoric noise + g's own model uncertainty (large far
from the historical data).

On the hot path g is evaluated at every cell × quadrature node at every step. Exact GP
prediction costs O(M²) per input for the variance, so for S ≤ 3 the map is also
tabulated once on a regular lattice over the inputs and linearly interpolated
(:meth:`LatentMap.predict_fast`); the tabulation error is measured by the tests and is
orders of magnitude below the MSEs the experiments report.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, cho_solve, solve_triangular

from aslap.gp.fit import SpatialModel, fit_gp
from aslap.models.lattice import Lattice
from aslap.models.propagation import LatentMoments, gauss_hermite, tabulated_moments

Array = NDArray[np.float64]

# Lattice nodes per input dimension for S = 1, 2, 3; larger S is predicted exactly.
_LATTICE = {1: 801, 2: 161, 3: 41}
_MARGIN = 0.5  # lattice reaches this fraction of the data range beyond it on each side
_CHUNK = 8192


class LatentMap:
    """g: observables → latent (mean, variance), learned from co-located history.

    Parameters
    ----------
    max_points : int
        At most this many historical samples are kept as g's training set (a seeded
        random subset); they set the cost of exact prediction, O(M²) per input.
    tabulate : bool
        Build the interpolation lattice (when S ≤ 3).
    """

    def __init__(self, max_points: int = 500, tabulate: bool = True):
        self.max_points = max_points
        self.tabulate = tabulate

    def fit(self, Z: Array, phi: Array, rng: np.random.Generator) -> LatentMap:
        """Fit on normalised observables ``Z`` (m, S) and latent values ``phi`` (m,)."""
        Z = np.asarray(Z, dtype=np.float64)
        phi = np.asarray(phi, dtype=np.float64)
        if Z.ndim != 2 or len(Z) != len(phi):
            raise ValueError(f"Z must have shape (m, S) and phi (m,), got {Z.shape}, {phi.shape}")
        if len(phi) > self.max_points:
            keep = np.sort(rng.choice(len(phi), self.max_points, replace=False))
            Z, phi = Z[keep], phi[keep]
        S = Z.shape[1]
        span = np.ptp(Z, axis=0)
        self.model_: SpatialModel = fit_gp(
            Z,
            phi,
            rng,
            length_scale=np.full(S, 0.3),
            length_bounds=(1e-2, 1e2),
            max_points=self.max_points,
        )
        K = self.model_.kernel(Z, Z)
        K[np.diag_indices_from(K)] += self.model_.noise
        self.chol_ = cho_factor(K, lower=True)
        self.alpha_ = cho_solve(self.chol_, phi - self.model_.mean)
        self.X_ = Z
        self.y_ = phi
        self.n_inputs_ = S
        self.low_ = Z.min(axis=0) - _MARGIN * span
        self.high_ = Z.max(axis=0) + _MARGIN * span
        self.table_ = None
        if self.tabulate and S in _LATTICE:
            size = _LATTICE[S]
            axes = [np.linspace(lo, hi, size) for lo, hi in zip(self.low_, self.high_, strict=True)]
            mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, S)
            m, v = self.predict(mesh)
            values = np.stack([m, v], axis=-1).reshape((size,) * S + (2,))
            self.table_ = Lattice(values, self.low_, self.high_)
            self.axes_ = axes
            # m_g, m_g², v_g at the nodes, for the exact expectations of wide cells.
            self.moment_tables_ = np.stack([m, m * m, v], axis=-1).reshape((size,) * S + (3,))
        return self

    @property
    def noise(self) -> float:
        """The aleatoric (white-noise) variance of g."""
        return self.model_.noise

    def predict(self, Z: Array) -> tuple[Array, Array]:
        """Exact GP prediction at inputs of shape (k, S): mean (k,), variance (k,)."""
        Z = np.atleast_2d(np.asarray(Z, dtype=np.float64))
        if Z.shape[1] != self.n_inputs_:
            raise ValueError(f"g expects inputs of shape (k, {self.n_inputs_}), got {Z.shape}")
        mean = np.empty(len(Z))
        var = np.empty(len(Z))
        prior = self.model_.kernel.amplitude + self.model_.noise
        L = self.chol_[0]
        for i in range(0, len(Z), _CHUNK):
            Ks = self.model_.kernel(Z[i : i + _CHUNK], self.X_)
            mean[i : i + _CHUNK] = self.model_.mean + Ks @ self.alpha_
            v = solve_triangular(L, Ks.T, lower=True, check_finite=False)
            var[i : i + _CHUNK] = prior - (v * v).sum(axis=0)
        return mean, np.maximum(var, self.model_.noise)

    def predict_fast(self, Z: Array) -> tuple[Array, Array]:
        """Like :meth:`predict`, from the lattice when there is one.

        Inputs beyond the lattice (half the historical range past the data on each side)
        are clamped to its edge, an approximation confined to far-out quadrature nodes.
        """
        if self.table_ is None:
            return self.predict(Z)
        mean, var = self.table_(Z)
        return mean, np.maximum(var, self.model_.noise)

    def moments(self, mean: Array, var: Array, points: int = 5) -> LatentMoments:
        """φ̂ from Ẑ's per-field means and variances (n, S), deterministically.

        With a lattice: :func:`~aslap.models.propagation.tabulated_moments` (exact
        expectations of the interpolant where Ẑ is wide, Gauss–Hermite where it is
        narrow). Without: Gauss–Hermite through the exact g.
        """
        if self.table_ is None:
            return gauss_hermite(mean, var, self.predict, points)
        out = tabulated_moments(
            mean,
            var,
            self.predict_fast,
            self.axes_,
            self.moment_tables_,
            np.broadcast_to(self.model_.kernel.length_scale, (self.n_inputs_,)),
            points,
        )
        # v_g never falls below the aleatoric noise (clamped like predict_fast).
        floor = self.model_.noise + out.epistemic
        return LatentMoments(out.mean, np.maximum(out.var, floor), out.epistemic)

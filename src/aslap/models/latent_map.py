"""g: the learned map from the S normalised observables to the normalised latent value.

A GP regression (squared-exponential ARD kernel plus white noise), fitted offline on the
historical co-located samples by scikit-learn. For an exact input z it predicts a mean
m_g(z) and a variance v_g(z) = aleatoric noise + g's own model uncertainty (large far
from the historical data).

On the hot path φ̂ = g(Ẑ) is needed at every cell at every step, so the Gaussian
expectations of g's mean, its square and its variance are tabulated once
(:attr:`LatentMap.expectations_`): for S ≤ 3 from g on a regular lattice
(:mod:`aslap.models.gaussian_tables`), for S > 3 from the kernel's product structure
without a lattice (:mod:`aslap.models.separable`). For S ≤ 3 the lattice also serves
Monte Carlo propagation (:meth:`LatentMap.predict_fast`). The errors of both are
measured by the tests.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, cho_solve, solve_triangular

from aslap.errors import NumericalError
from aslap.gp.fit import SpatialModel, fit_gp
from aslap.models.gaussian_tables import GaussianTables
from aslap.models.lattice import Lattice
from aslap.models.propagation import LatentBelief, LatentMoments, check_moments, gauss_hermite
from aslap.models.separable import SeparableMoments, TablesTooLarge

Array = NDArray[np.float64]

# Lattice nodes per input dimension for S = 1, 2, 3; larger S is predicted exactly. The
# fine lattice (g's mean and its square, whose interpolation error matters most) has
# _REFINE times as many intervals.
_LATTICE = {1: 801, 2: 161, 3: 41}
_REFINE = 4
_TUCKER_TOL = 1e-7  # largest error of the compressed tables on the lattice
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

    def fit(
        self, Z: Array, phi: Array, rng: np.random.Generator, input_sd: Array | None = None
    ) -> LatentMap:
        """Fit on normalised observables ``Z`` (m, S) and latent values ``phi`` (m,).

        ``input_sd`` (S,): the largest standard deviation Ẑ will have per field (its
        prior's), the extent of the propagation tables in σ; default: the lattice's
        width. Larger ones are still handled, by a slower direct computation.
        """
        Z = np.asarray(Z, dtype=np.float64)
        phi = np.asarray(phi, dtype=np.float64)
        if Z.ndim != 2 or len(Z) != len(phi):
            raise ValueError(f"Z must have shape (m, S) and phi (m,), got {Z.shape}, {phi.shape}")
        if len(phi) > self.max_points:
            keep = np.sort(rng.choice(len(phi), self.max_points, replace=False))
            Z, phi = Z[keep], phi[keep]
        S = Z.shape[1]
        model = fit_gp(
            Z,
            phi,
            rng,
            length_scale=np.full(S, 0.3),
            length_bounds=(1e-2, 1e2),
            max_points=self.max_points,
        )
        return self._build(model, Z, phi, input_sd, rng)

    def _build(
        self,
        model: SpatialModel,
        Z: Array,
        phi: Array,
        input_sd: Array | None,
        rng: np.random.Generator | None,
        stored: dict[str, Array] | None = None,
    ) -> LatentMap:
        """Everything from the fitted hyperparameters and the training set on: the
        solve and the tables (deterministic, but for the CP fit's random start for
        S > 3: ``rng``). ``stored``: the lattice and the tables' decompositions computed
        before (:meth:`to_state`), taken instead of computing them again (the slow
        part; ``rng`` is then not needed)."""
        S = Z.shape[1]
        span = np.ptp(Z, axis=0)
        self.model_: SpatialModel = model
        self.input_sd_ = None if input_sd is None else np.asarray(input_sd, dtype=np.float64)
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
        self.expectations_: GaussianTables | SeparableMoments | None = None
        # Why there are no expectation tables though ``tabulate`` asked for them.
        self.no_tables_: str | None = None
        sd_max = (self.high_ - self.low_) if input_sd is None else input_sd
        if self.tabulate and S in _LATTICE:
            size = _LATTICE[S]
            axes = [np.linspace(lo, hi, size) for lo, hi in zip(self.low_, self.high_, strict=True)]
            if stored is None:
                mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, S)
                m, v = self.predict(mesh)
                values = np.stack([m, v], axis=-1).reshape((size,) * S + (2,))
            else:
                values = np.asarray(stored["lattice"], dtype=np.float64)
                if values.shape != (size,) * S + (2,):
                    raise ValueError(f"g's lattice has shape {values.shape}")
            self.lattice_values_ = values
            self.table_ = Lattice(values, self.low_, self.high_)
            self.axes_ = axes
            fine = (size - 1) * _REFINE + 1
            fine_axes = [
                np.linspace(lo, hi, fine) for lo, hi in zip(self.low_, self.high_, strict=True)
            ]
            # Centred on g's prior mean c: E[m] = c + E[m − c] and
            # Var[m] = E[(m − c)²] − E[m − c]², with less cancellation than E[m²] − E[m]².
            if stored is None:
                centred = self.mean_on_lattice(fine_axes) - self.model_.mean
                sources = [centred, centred * centred, values[..., 1]]
                decompositions = None
            else:
                sources = [None, None, None]
                decompositions = [
                    (
                        stored[f"t{c}_core"],
                        [stored[f"t{c}_U{s}"] for s in range(S)],
                    )
                    for c in range(3)
                ]
            self.expectations_ = GaussianTables(
                fine_axes,
                [
                    (sources[0], 1, _TUCKER_TOL),
                    (sources[1], 1, _TUCKER_TOL),
                    (sources[2], _REFINE, _TUCKER_TOL),
                ],
                sd_max,
                decompositions=decompositions,
            )
        elif self.tabulate:
            # Too many inputs for a lattice: the same expectations from the kernel's
            # product structure (aslap.models.separable).
            ls = np.broadcast_to(
                np.asarray(self.model_.kernel.length_scale, dtype=np.float64), (S,)
            )
            parts = None
            if stored is not None:
                parts = {k[3:]: v for k, v in stored.items() if k.startswith("sm_")}
            try:
                self.expectations_ = SeparableMoments(
                    Z,
                    self.model_.kernel.amplitude * self.alpha_,
                    ls,
                    self.model_.noise,
                    self.low_,
                    self.high_,
                    sd_max,
                    rng,
                    parts=parts or None,
                )
            except TablesTooLarge as err:
                # Refused before they were allocated: g goes on without tables (exact
                # predictions; Monte Carlo propagation), and says why.
                self.no_tables_ = str(err)
        return self

    def mean_on_lattice(self, axes: list[Array]) -> Array:
        """m_g on the lattice ``axes`` without evaluating it node by node.

        The kernel is a product over inputs, so m_g(z) = μ₀ + a Σ_i α_i Π_s k_s(z_s, x_is):
        a sum of M outer products of per-axis kernel columns, one matrix product per axis.
        """
        k = self.model_.kernel
        ls = np.broadcast_to(np.asarray(k.length_scale, dtype=np.float64), (self.n_inputs_,))
        cols = [
            np.exp(-0.5 * ((a[:, None] - self.X_[None, :, s]) / ls[s]) ** 2)
            for s, a in enumerate(axes)
        ]
        prod = cols[0] * (k.amplitude * self.alpha_)  # (L_1, M): Khatri–Rao, grown per axis
        for C in cols[1:-1]:
            prod = (prod[:, None, :] * C[None, :, :]).reshape(-1, len(self.X_))
        out = prod @ cols[-1].T if len(cols) > 1 else prod.sum(axis=1)
        return self.model_.mean + out.reshape(tuple(len(a) for a in axes))

    def to_state(self) -> tuple[dict, dict[str, Array]]:
        """What rebuilds this g exactly (:meth:`from_state`): JSON-ready numbers and
        arrays: g's training set and hyperparameters, and the slow, deterministic part of
        its expectation tables (the lattice and the tables' decompositions); the rest of
        the tables is rebuilt from them."""
        meta = {
            "max_points": self.max_points,
            "tabulate": self.tabulate,
            "model": self.model_.to_dict(),
        }
        arrays = {"X": self.X_, "y": self.y_}
        if self.input_sd_ is not None:
            arrays["input_sd"] = self.input_sd_
        if isinstance(self.expectations_, GaussianTables):
            arrays["lattice"] = self.lattice_values_
            for c, (core, factors) in enumerate(self.expectations_.decompositions_):
                arrays[f"t{c}_core"] = core
                arrays |= {f"t{c}_U{s}": U for s, U in enumerate(factors)}
        elif isinstance(self.expectations_, SeparableMoments):
            arrays |= {f"sm_{k}": v for k, v in self.expectations_.parts().items()}
        return meta, arrays

    @classmethod
    def from_state(cls, meta: dict, arrays: dict[str, Array]) -> LatentMap:
        """The g :meth:`to_state` describes, with identical predictions."""
        g = cls(int(meta["max_points"]), bool(meta["tabulate"]))
        model = SpatialModel.from_dict(meta["model"])
        return g._build(
            model,
            np.asarray(arrays["X"], dtype=np.float64),
            np.asarray(arrays["y"], dtype=np.float64),
            arrays.get("input_sd"),
            None,
            arrays if "lattice" in arrays or "sm_core" in arrays else None,
        )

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

    def moments(self, mean: Array, var: Array, points: int = 5) -> LatentBelief:
        """φ̂ from Ẑ's per-field means and variances (n, S), deterministically.

        With expectation tables: a :class:`TabulatedLatent` (exact Gaussian
        expectations of g's tabulated forms, computed where they are read). Without
        (``tabulate=False``): Gauss–Hermite through the exact g with ``points`` nodes
        per field.
        """
        if self.expectations_ is None:
            return gauss_hermite(mean, var, self.predict, points)
        mean, var = check_moments(mean, var)
        return TabulatedLatent(self, np.ascontiguousarray(mean.T), np.sqrt(var.T))

    def latent_moments(self, mean: Array, sd: Array) -> LatentMoments:
        """φ̂ at k inputs from Ẑ's means and standard deviations (S, k), read from the
        expectation tables: arrays of shape (k,)."""
        # The planners read here: the arithmetic their decisions were made with
        # (GaussianTables.evaluate_exact); the fast read is for every cell.
        ev = self.expectations_.evaluate_exact(mean, sd)
        # v_g never falls below the aleatoric noise (clamped like predict_fast).
        var = np.maximum(ev.aleatoric, self.noise) + ev.epistemic
        if not np.isfinite(var).all():
            raise NumericalError("the latent belief has non-finite values")
        return LatentMoments(self.model_.mean + ev.mean, var, ev.epistemic)


class TabulatedLatent:
    """φ̂ of a tabulated g at every cell, evaluated lazily.

    The mean at every cell costs one table (the mission's MSE reads it at every step);
    the variance needs the others, so :meth:`at` computes it only at the cells asked
    for, and :attr:`var` / :attr:`epistemic` at every cell on first access.
    """

    def __init__(self, g: LatentMap, mean: Array, sd: Array, latent_mean: Array | None = None):
        """``mean`` and ``sd`` are Ẑ's, shape (S, n); ``latent_mean`` (n,), φ̂'s mean if
        it is already known (it is then not looked up again)."""
        self._g, self._zmean, self._zsd = g, mean, sd
        self._mean: Array | None = latent_mean
        self._full: LatentMoments | None = None

    @property
    def mean(self) -> Array:
        if self._mean is None:
            self._mean = self._g.model_.mean + self._g.expectations_.mean(self._zmean, self._zsd)
            if not np.isfinite(self._mean).all():
                raise NumericalError("the latent belief has non-finite values")
        return self._mean

    def at(self, cells: NDArray[np.int64]) -> LatentMoments:
        cells = np.asarray(cells, dtype=np.int64)
        return self._g.latent_moments(self._zmean[:, cells], self._zsd[:, cells])

    def _all(self) -> LatentMoments:
        if self._full is None:
            self._full = self.at(np.arange(self._zmean.shape[1]))
        return self._full

    @property
    def var(self) -> Array:
        return self._all().var

    @property
    def epistemic(self) -> Array:
        return self._all().epistemic

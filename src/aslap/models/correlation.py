"""h_s: from one sensor's reading, the value and variance of the other fields there.

As in the paper (Sec. IV-C): bin the historical values of field s, compute the mean and
standard deviation of every other field s' per bin, and GP-regress both on the bin
centres. A reading z_s then becomes, for each s', a pseudo-observation of s' at the same
spot with the predicted mean and the predicted variance as its own noise.

``refine`` (Algorithm 1, line 9) adds co-located pairs seen during a mission to the bin
statistics and re-solves the two small GPs with their offline-fitted kernels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from aslap.errors import InputError
from aslap.gp.fit import SpatialModel, fit_gp

Array = NDArray[np.float64]

_MIN_COUNT = 5  # a bin with fewer samples gives no usable standard deviation
_STD_FLOOR = 1e-3  # normalised units; a predicted spread never drops below this


@dataclass(frozen=True)
class _BinRegression:
    """Dense GP regression of one statistic on bin centres (a few dozen points)."""

    model: SpatialModel
    x: Array
    alpha: Array

    @classmethod
    def solve(cls, model: SpatialModel, x: Array, y: Array) -> _BinRegression:
        K = model.kernel(x[:, None], x[:, None])
        K[np.diag_indices_from(K)] += model.noise
        # A few dozen bins, solved at every refine: numpy's direct solve has the least
        # call overhead (K is well conditioned by the fitted noise).
        return cls(model, x, np.linalg.solve(K, y - model.mean))

    def __call__(self, z: Array) -> Array:
        # The 1-D squared exponential written out: a few readings per call, where the
        # general kernel's bookkeeping would cost more than the arithmetic.
        k = self.model.kernel
        d = (z[:, None] - self.x[None, :]) * (1.0 / float(k.length_scale))
        return self.model.mean + (k.amplitude * np.exp(-0.5 * d * d)) @ self.alpha


class CorrelationModel:
    """h_s for one source sensor s: reading z_s → mean and variance of each target s'.

    Parameters
    ----------
    bins : int
        Equal-width bins over the source's historical range.
    """

    def __init__(self, bins: int = 20):
        self.bins = bins

    def fit(self, Z: Array, source: int, rng: np.random.Generator) -> CorrelationModel:
        """Learn h_source from normalised co-located history ``Z`` of shape (m, S)."""
        Z = np.asarray(Z, dtype=np.float64)
        if Z.ndim != 2 or Z.shape[1] < 2:
            raise ValueError(f"h_s needs co-located history of shape (m, S ≥ 2), got {Z.shape}")
        S = Z.shape[1]
        self.source_ = source
        self.targets_ = tuple(s for s in range(S) if s != source)
        z = Z[:, source]
        self.edges_ = np.linspace(z.min(), z.max(), self.bins + 1)
        self.centres_ = 0.5 * (self.edges_[1:] + self.edges_[:-1])
        b = self._bin(z)
        T = Z[:, self.targets_]
        ones = np.ones(len(z))
        self.count_ = np.stack([np.bincount(b, ones, self.bins) for _ in self.targets_], 1)
        self.sum_ = np.stack([np.bincount(b, T[:, j], self.bins) for j in range(T.shape[1])], 1)
        self.sumsq_ = np.stack(
            [np.bincount(b, T[:, j] ** 2, self.bins) for j in range(T.shape[1])], 1
        )
        mean, std, keep = self._stats()
        width = float(self.edges_[1] - self.edges_[0])
        bounds = (width, 10.0 * (self.edges_[-1] - self.edges_[0]))
        if (keep.sum(axis=0) < 3).any():
            raise InputError(
                f"h_{source}: fewer than 3 bins hold {_MIN_COUNT} samples; the history is too "
                "small to learn a correlation model"
            )

        def fit(stat: Array, j: int) -> SpatialModel:
            x = self.centres_[keep[:, j], None]
            return fit_gp(x, stat[keep[:, j], j], rng, length_scale=5 * width, length_bounds=bounds)

        self.mean_models_ = tuple(fit(mean, j) for j in range(len(self.targets_)))
        self.std_models_ = tuple(fit(std, j) for j in range(len(self.targets_)))
        self._solve()
        return self

    def to_state(self) -> tuple[dict, dict[str, Array]]:
        """What rebuilds this h_s exactly (:meth:`from_state`): the bins' sufficient
        statistics and the fitted kernels; the regressions are solved again from them."""
        meta = {
            "bins": self.bins,
            "source": self.source_,
            "targets": list(self.targets_),
            "mean_models": [m.to_dict() for m in self.mean_models_],
            "std_models": [m.to_dict() for m in self.std_models_],
        }
        arrays = {"edges": self.edges_, "count": self.count_, "sum": self.sum_}
        arrays["sumsq"] = self.sumsq_
        return meta, arrays

    @classmethod
    def from_state(cls, meta: dict, arrays: dict[str, Array]) -> CorrelationModel:
        h = cls(int(meta["bins"]))
        h.source_ = int(meta["source"])
        h.targets_ = tuple(int(t) for t in meta["targets"])
        h.edges_ = np.asarray(arrays["edges"], dtype=np.float64)
        h.centres_ = 0.5 * (h.edges_[1:] + h.edges_[:-1])
        for name in ("count", "sum", "sumsq"):
            setattr(h, name + "_", np.asarray(arrays[name], dtype=np.float64))
        h.mean_models_ = tuple(SpatialModel.from_dict(d) for d in meta["mean_models"])
        h.std_models_ = tuple(SpatialModel.from_dict(d) for d in meta["std_models"])
        shapes = {h.count_.shape, h.sum_.shape, h.sumsq_.shape}
        if shapes != {(h.bins, len(h.targets_))} or len(h.edges_) != h.bins + 1:
            raise ValueError("h_s statistics have inconsistent shapes")
        h._solve()
        return h

    def _bin(self, z: Array) -> NDArray[np.int64]:
        # Readings beyond the historical range fall into the edge bins.
        return np.clip(np.searchsorted(self.edges_, z, side="right") - 1, 0, self.bins - 1)

    def _stats(self) -> tuple[Array, Array, NDArray[np.bool_]]:
        n = self.count_
        keep = n >= _MIN_COUNT
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self.sum_ / n
            var = np.maximum(self.sumsq_ / n - mean**2, 0.0) * n / np.maximum(n - 1, 1)
        return mean, np.sqrt(var), keep

    def _solve(self) -> None:
        mean, std, keep = self._stats()

        def solve(models: tuple[SpatialModel, ...], stat: Array) -> tuple[_BinRegression, ...]:
            return tuple(
                _BinRegression.solve(m, self.centres_[keep[:, j]], stat[keep[:, j], j])
                for j, m in enumerate(models)
            )

        self.mean_reg_ = solve(self.mean_models_, mean)
        self.std_reg_ = solve(self.std_models_, std)
        self.std_floor_ = max(_STD_FLOOR, 0.25 * float(std[keep].min()))
        # The same weights over every bin centre (zero where a bin is not used), so the
        # predictions of many refined copies of one model stack (see predict_many).
        self.weights_ = np.zeros((2, len(self.targets_), self.bins))
        for j in range(len(self.targets_)):
            self.weights_[0, j, keep[:, j]] = self.mean_reg_[j].alpha
            self.weights_[1, j, keep[:, j]] = self.std_reg_[j].alpha

    @staticmethod
    def predict_many(models: list[CorrelationModel], z: Array, target: int) -> tuple[Array, Array]:
        """Mean and variance of field ``target`` from readings z[b] of models[b]: refined
        copies of one h_s (same bins and kernels), evaluated in one pass. ``z`` has shape
        (B,) or (B, M) (M readings per model); so do both results."""
        first = models[0]
        j = first.targets_.index(target)
        W = np.stack([m.weights_[:, j] for m in models])  # (B, 2, bins)
        z = np.asarray(z, dtype=np.float64)
        zz = z if z.ndim == 2 else z[:, None]
        out = []
        for stat, reg in ((0, first.mean_models_[j]), (1, first.std_models_[j])):
            k = reg.kernel
            d = (zz[..., None] - first.centres_) * (1.0 / float(k.length_scale))
            out.append(
                reg.mean + np.einsum("bmc,bc->bm", k.amplitude * np.exp(-0.5 * d * d), W[:, stat])
            )
        floor = np.array([m.std_floor_ for m in models])[:, None]
        std = np.maximum(out[1], floor)
        mean, var = out[0], std * std
        return (mean, var) if z.ndim == 2 else (mean[:, 0], var[:, 0])

    def predict(self, z: Array) -> tuple[Array, Array]:
        """For source readings z of shape (k,): means and variances of the targets,
        each of shape (k, S-1), in the order of :attr:`targets_` (direct GP solve on the
        bin centres: a few dozen points, cheaper than any table at one reading a call)."""
        z = np.atleast_1d(np.asarray(z, dtype=np.float64))
        k = len(self.targets_)
        mean, std = np.empty((len(z), k)), np.empty((len(z), k))
        for j in range(k):
            mean[:, j] = self.mean_reg_[j](z)
            std[:, j] = self.std_reg_[j](z)
        np.maximum(std, self.std_floor_, out=std)
        return mean, std * std

    def refine(self, pairs: list[tuple[float, int, float]]) -> CorrelationModel:
        """A copy updated with co-located readings (Algorithm 1, line 9).

        Parameters
        ----------
        pairs : list of (z_source, target_field, z_target)
            Readings of the source and of a target field taken in the same cell.
        """
        new = object.__new__(CorrelationModel)
        new.__dict__.update(self.__dict__)
        new.count_ = self.count_.copy()
        new.sum_ = self.sum_.copy()
        new.sumsq_ = self.sumsq_.copy()
        col = {t: j for j, t in enumerate(self.targets_)}
        for zs, target, zt in pairs:
            b = int(new._bin(np.array([zs]))[0])
            j = col[target]
            new.count_[b, j] += 1.0
            new.sum_[b, j] += zt
            new.sumsq_[b, j] += zt * zt
        new._solve()
        return new


@dataclass(frozen=True)
class ResidualModel:
    """How the error of h_s's pseudo-readings of one target field is spread in space.

    A pseudo-reading of field s′ from a reading of s at x has the error
    e(x) = z_s′(x) − m_h(z_s(x)), of variance τ²(z_s) (h_s's predicted variance). The error
    belongs to the place: two pseudo-readings at the same or nearby places share it. It
    is modelled as τ · (√ρ u(x) + √(1 − ρ) ε), u a unit-variance GP with a squared-
    exponential kernel of length ``length_scale`` (the place part), ε independent per
    reading (the visit part: sensor noise and what varies below the scale of a place).

    Attributes
    ----------
    place_fraction : float
        ρ, the share of τ² that belongs to the place.
    length_scale : float
        Metres.
    """

    place_fraction: float
    length_scale: float

    @classmethod
    def fit(
        cls, h: CorrelationModel, Z: Array, xy: Array, target: int, rng: np.random.Generator
    ) -> ResidualModel:
        """Learn ρ and the length scale from the history: the standardised errors of h's
        predictions of ``target`` at the survey's samples, fitted by a spatial GP
        (squared exponential plus white noise, maximum likelihood); ρ is the kernel's
        share of the fitted variance.

        Parameters
        ----------
        Z : ndarray of shape (m, S)
            Normalised co-located history.
        xy : ndarray of shape (m, 2)
            The samples' positions in metres.
        """
        mean, var = h.predict(Z[:, h.source_])
        j = h.targets_.index(target)
        e = (Z[:, target] - mean[:, j]) / np.sqrt(var[:, j])
        extent = float(max(np.ptp(xy[:, 0]), np.ptp(xy[:, 1])))
        model = fit_gp(
            xy, e, rng, length_scale=extent / 20, length_bounds=(extent / 500, 5 * extent)
        )
        amp = model.kernel.amplitude
        return cls(amp / (amp + model.noise), float(model.kernel.length_scale))

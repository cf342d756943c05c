"""Offline fitting of GP hyperparameters (scikit-learn) and dense GP regression.

Offline work is not on the hot path, so it uses scikit-learn's maximum-likelihood fit;
the fitted kernel is converted to :class:`~aslap.gp.kernels.RBF` for the mission.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, cho_solve

from aslap.gp.kernels import RBF

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SpatialModel:
    """A fitted GP prior of one field: f ~ GP(mean, kernel), readings add N(0, noise).

    Attributes
    ----------
    kernel : RBF
        Spatial covariance (isotropic, metres).
    noise : float
        White-noise variance of a reading (the fitted ``WhiteKernel`` term).
    mean : float
        Constant prior mean.
    """

    kernel: RBF
    noise: float
    mean: float

    def to_dict(self) -> dict:
        """JSON-ready; :meth:`from_dict` rebuilds it exactly (floats round-trip)."""
        ls = self.kernel.length_scale
        return {
            "amplitude": float(self.kernel.amplitude),
            "length_scale": [float(v) for v in ls] if np.ndim(ls) else float(ls),
            "noise": float(self.noise),
            "mean": float(self.mean),
        }

    @classmethod
    def from_dict(cls, d: dict) -> SpatialModel:
        ls = d["length_scale"]
        ls = tuple(float(v) for v in ls) if isinstance(ls, list) else float(ls)
        return cls(RBF(float(d["amplitude"]), ls), float(d["noise"]), float(d["mean"]))


def fit_gp(
    X: Array,
    y: Array,
    rng: np.random.Generator,
    *,
    length_scale: float | Array,
    length_bounds: tuple[float, float],
    max_points: int = 500,
) -> SpatialModel:
    """Fit amplitude, length scale(s) and noise by maximum likelihood on a subsample.

    Parameters
    ----------
    X : ndarray of shape (m, d)
    y : ndarray of shape (m,)
    rng : numpy.random.Generator
        Chooses the subsample.
    length_scale : float or ndarray of shape (d,)
        Starting value; an array gives one length scale per dimension (ARD).
    length_bounds : (low, high)
        Search interval for every length scale.
    max_points : int
        At most this many samples enter the likelihood (O(m³) per iteration).
    """
    # Imported here: scikit-learn is for offline fitting only, and mission workers, which
    # never fit, then start without loading it.
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF as SkRBF
    from sklearn.gaussian_process.kernels import ConstantKernel, WhiteKernel

    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if len(y) > max_points:
        idx = np.sort(rng.choice(len(y), size=max_points, replace=False))
        X, y = X[idx], y[idx]
    mean = float(y.mean())
    var = float(y.var()) or 1e-6
    kernel = ConstantKernel(var, (var * 1e-3, var * 1e2)) * SkRBF(
        length_scale, length_bounds
    ) + WhiteKernel(var * 1e-2, (var * 1e-8, var))
    gpr = GaussianProcessRegressor(kernel=kernel, normalize_y=False, optimizer="fmin_l_bfgs_b")
    with warnings.catch_warnings():
        # A length scale at its bound is a legitimate answer (a nearly flat field).
        warnings.simplefilter("ignore", ConvergenceWarning)
        gpr.fit(X, y - mean)
    k = gpr.kernel_
    amp = float(k.k1.k1.constant_value)
    ls = k.k1.k2.length_scale
    ls_out = float(ls) if np.ndim(ls) == 0 else tuple(float(v) for v in ls)
    return SpatialModel(RBF(amp, ls_out), float(k.k2.noise_level), mean)


def dense_posterior_mean(
    model: SpatialModel, X: Array, y: Array, Xs: Array, noise: Array | None = None
) -> Array:
    """Posterior mean at ``Xs`` (shape (k, d)) given all of ``X`` (m, d), ``y`` (m,).

    A direct Cholesky solve (R&W Alg. 2.1, lines 2–4); used for ground truth.
    ``noise`` (m,) gives each observation its own noise variance (default: the
    model's).
    """
    K = model.kernel(X, X)
    K[np.diag_indices_from(K)] += model.noise if noise is None else noise
    alpha = cho_solve(cho_factor(K, lower=True), np.asarray(y) - model.mean)
    return model.mean + model.kernel(Xs, X) @ alpha


def pool_samples(X: Array, Y: Array, size: float) -> tuple[Array, Array, Array]:
    """Pool samples falling in the same ``size``-metre square.

    Returns the mean position (k, d), the mean value of every column of ``Y`` (k, c) and
    the number of samples pooled (k,). Observations with independent noise σ² at one
    place are, for a GP, exactly one observation of their mean with noise σ²/count;
    pooling within a square much smaller than the kernel's length scale is that identity
    up to the (size/ℓ)² smoothness of the field inside the square. It makes the ground
    truth's dense solve O(k³) instead of O(m³) for densely logged tracks.
    """
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64).reshape(len(X), -1)
    keys = np.floor((X - X.min(axis=0)) / size).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    k = len(counts)
    pos = np.stack([np.bincount(inverse, X[:, j], k) for j in range(X.shape[1])], 1)
    val = np.stack([np.bincount(inverse, Y[:, j], k) for j in range(Y.shape[1])], 1)
    return pos / counts[:, None], val / counts[:, None], counts.astype(np.float64)

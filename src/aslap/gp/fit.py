"""Offline fitting of GP hyperparameters (scikit-learn) and dense GP regression.

Offline work is not on the hot path, so it uses scikit-learn's maximum-likelihood fit;
the fitted kernel is converted to :class:`~aslap.gp.kernels.RBF` for the mission.

A fit is a pure function of its inputs, so its answer is kept in the user cache
(``fits/`` under :func:`aslap.data.fetch.cache_dir`), named by the SHA-256 of
everything it depends on: the samples, the start and bounds, the fitting code itself
(the SHA-256 of this module's and :mod:`aslap.gp.kernels`' source, so a change to the
fit can never read an old answer), the versions of scikit-learn, SciPy and NumPy, and
the BLAS library in effect (its build, version, file and threads) and numpy's SIMD
kernels (sums split over more threads, or another kernel, round differently).
Building the same world again (every ``aslap experiment`` on the same survey) then
skips the fits, most of its build time, and gets the same hyperparameters to the bit
(JSON floats round-trip).
``ASLAP_FIT_CACHE=0`` turns it off; an entry that cannot be read or holds no valid
answer is fitted again and replaced. Processes fitting the same at once fit it once
(:func:`aslap.data.fetch.computing`).
"""

from __future__ import annotations

import functools
import json
import math
import os
import warnings
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

import numpy as np
import scipy
from numpy.typing import NDArray
from scipy.linalg import cho_factor, cho_solve
from threadpoolctl import threadpool_info

try:
    from numpy._core import _multiarray_umath as _umath
except ImportError:  # numpy < 2 kept it elsewhere: the key then goes without it
    _umath = None

from aslap.data.fetch import cache_dir, computing
from aslap.gp import kernels
from aslap.gp.kernels import RBF
from aslap.io import atomic_write, json_text, sha256_hex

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
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if len(y) > max_points:
        idx = np.sort(rng.choice(len(y), size=max_points, replace=False))
        X, y = X[idx], y[idx]
    mean = float(y.mean())
    entry = _cache_entry(X, y, length_scale, length_bounds)
    kept = _read_fit(entry)
    if kept is not None:
        return SpatialModel(kept[0], kept[1], mean)
    if entry is None:
        return _maximum_likelihood(X, y, length_scale, length_bounds, mean)
    with computing(entry):  # another process fitting the same: wait, then read it
        kept = _read_fit(entry)
        if kept is not None:
            return SpatialModel(kept[0], kept[1], mean)
        model = _maximum_likelihood(X, y, length_scale, length_bounds, mean)
        _write_fit(entry, model)
    return model


def _maximum_likelihood(
    X: Array, y: Array, length_scale: float | Array, length_bounds: tuple[float, float], mean: float
) -> SpatialModel:
    """scikit-learn's maximum-likelihood fit of the samples (already subsampled)."""
    # Imported here: scikit-learn is for offline fitting only, and mission workers, which
    # never fit, then start without loading it.
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF as SkRBF
    from sklearn.gaussian_process.kernels import ConstantKernel, WhiteKernel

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


@functools.cache
def _code_digest() -> str:
    """The SHA-256 of the fitting code's source (this module and the kernels)."""
    return sha256_hex(Path(__file__).read_bytes() + Path(kernels.__file__).read_bytes())


@functools.cache
def _numpy_kernels() -> list[str]:
    """The SIMD targets numpy dispatches to on this processor (AVX2, AVX-512 …): its
    kernels round sums differently, so a fit made with others is another fit. (numpy
    exposes them only in a private module; an empty list where it moved.)"""
    if _umath is None:
        return []
    features = getattr(_umath, "__cpu_features__", {})
    return [k for k in getattr(_umath, "__cpu_dispatch__", []) if features.get(k)]


def arithmetic() -> dict:
    """What decides the last bits of a computation besides its inputs and code: the
    versions of NumPy and SciPy, the BLAS in effect and numpy's SIMD kernels (the keys
    of the caches of computed results: the fits here, g's tables in
    :mod:`aslap.models.table_cache`)."""
    return {
        "versions": [scipy.__version__, np.__version__],
        "blas": _blas(),
        "numpy_kernels": _numpy_kernels(),
    }


def _blas() -> list:
    """The BLAS libraries loaded: (build, version, file, architecture, threads)."""
    return sorted(
        (
            i["internal_api"],
            i.get("version"),
            i["filepath"],
            i.get("architecture"),
            i["num_threads"],
        )
        for i in threadpool_info()
        if i["user_api"] == "blas"
    )


def _cache_entry(
    X: Array, y: Array, length_scale: float | Array, length_bounds: tuple[float, float]
) -> Path | None:
    """The cache file of a fit of these inputs (None: the cache is off)."""
    if os.environ.get("ASLAP_FIT_CACHE", "1") == "0":
        return None
    head = json_text(
        {
            "code": _code_digest(),
            "versions": [version("scikit-learn"), scipy.__version__, np.__version__],
            "blas": _blas(),
            "numpy_kernels": _numpy_kernels(),
            "shape": list(X.shape),
            "length_scale": np.asarray(length_scale, dtype=np.float64).tolist(),
            "length_bounds": [float(v) for v in length_bounds],
        },
        indent=None,
    ).encode()
    body = np.ascontiguousarray(X).tobytes() + np.ascontiguousarray(y).tobytes()
    return cache_dir() / "fits" / f"{sha256_hex(head + body)}.json"


def _read_fit(entry: Path | None) -> tuple[RBF, float] | None:
    """The kernel and noise kept in ``entry``, or None (absent, unreadable, invalid)."""
    if entry is None:
        return None
    try:
        doc = json.loads(entry.read_text(encoding="utf-8"))
        amp, noise, ls = doc["amplitude"], doc["noise"], doc["length_scale"]
        values = [amp, noise, *(ls if isinstance(ls, list) else [ls])]
        if not all(type(v) is float and math.isfinite(v) and v > 0 for v in values):
            return None
    except (OSError, ValueError, TypeError, KeyError):
        return None
    return RBF(amp, tuple(ls) if isinstance(ls, list) else ls), noise


def _write_fit(entry: Path, model: SpatialModel) -> None:
    """Keep a fit's answer; a cache that cannot be written is skipped."""
    doc = model.to_dict()
    del doc["mean"]  # the samples' mean, not fitted
    text = json_text(doc)
    try:
        entry.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(entry, lambda p: p.write_text(text, encoding="utf-8"))
    except OSError:
        pass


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

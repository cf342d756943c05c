"""Pushing the observable belief Ẑ through g to get the latent belief φ̂.

At a cell, Ẑ(x) ~ N(μ, diag σ²) (one independent GP per observable field) and g gives,
for an exact input z, a Gaussian with mean m_g(z) and variance v_g(z) (aleatoric plus
g's own model uncertainty). By the law of total variance

    E[φ̂]   = E[m_g(Z)]
    Var[φ̂] = E[v_g(Z)] + Var[m_g(Z)]
              ╰ g's part ╯ ╰ epistemic: the part measuring Ẑ reduces ╯

The paper estimates both by sampling Z (:func:`monte_carlo`); :func:`gauss_hermite`
computes the same expectations by tensor-product Gauss–Hermite quadrature, which is
deterministic and exact for polynomial g up to degree 2q-1 in each input. For a g
tabulated on a lattice the expectations are exact sums of one-dimensional ones
(:func:`hat_expectations`), which :mod:`aslap.models.gaussian_tables` precomputes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from itertools import product
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr

Array = NDArray[np.float64]
Predict = Callable[[Array], tuple[Array, Array]]


@dataclass(frozen=True)
class LatentMoments:
    """φ̂ at n cells.

    Attributes
    ----------
    mean : ndarray of shape (n,)
    var : ndarray of shape (n,)
        Total variance E[v_g] + Var[m_g].
    epistemic : ndarray of shape (n,)
        Var[m_g(Z)] alone: the variance that measuring the observables can remove.
    """

    mean: Array
    var: Array
    epistemic: Array

    def at(self, cells: NDArray[np.int64]) -> LatentMoments:
        """φ̂ at the given cells only."""
        return LatentMoments(self.mean[cells], self.var[cells], self.epistemic[cells])


class LatentBelief(Protocol):
    """φ̂ at every cell, possibly computed only where it is read."""

    @property
    def mean(self) -> Array: ...

    @property
    def var(self) -> Array: ...

    @property
    def epistemic(self) -> Array: ...

    def at(self, cells: NDArray[np.int64]) -> LatentMoments: ...


def check_moments(mean: Array, var: Array) -> tuple[Array, Array]:
    """Ẑ's means and variances as float arrays of one shape (n, S), variances ≥ 0."""
    mean = np.asarray(mean, dtype=np.float64)
    var = np.asarray(var, dtype=np.float64)
    if mean.ndim != 2 or mean.shape != var.shape:
        raise ValueError(
            f"mean and var must both have shape (n, S), got {mean.shape} and {var.shape}"
        )
    return mean, np.maximum(var, 0.0)


@lru_cache(maxsize=32)
def quadrature_rule(S: int, points: int) -> tuple[Array, Array]:
    """Standard-normal tensor-product nodes (q^S, S) and weights (q^S,) summing to 1.

    Cached (read-only arrays): the rule is the same at every step of a mission.
    """
    t, w = np.polynomial.hermite_e.hermegauss(points)
    w = w / w.sum()
    nodes = np.array(list(product(t, repeat=S)), dtype=np.float64).reshape(-1, S)
    weights = np.array([np.prod(c) for c in product(w, repeat=S)], dtype=np.float64)
    nodes.flags.writeable = False
    weights.flags.writeable = False
    return nodes, weights


def gauss_hermite(mean: Array, var: Array, predict: Predict, points: int = 5) -> LatentMoments:
    """φ̂ by Gauss–Hermite quadrature with ``points`` nodes per observable.

    Parameters
    ----------
    mean, var : ndarray of shape (n, S)
        Ẑ's per-field posterior means and variances at n cells.
    predict : callable
        g: inputs of shape (k, S) → (mean (k,), variance (k,)).
    """
    mean, var = check_moments(mean, var)
    n, S = mean.shape
    nodes, weights = quadrature_rule(S, points)
    sd = np.sqrt(var)
    # Inputs (n·q^S, S) built column by column: a Fortran-ordered array, whose contiguous
    # columns are what the tabulated g works on fastest.
    z = np.empty((S, n, len(weights)))
    for s in range(S):
        np.multiply(sd[:, s, None], nodes[None, :, s], out=z[s])
        z[s] += mean[:, s, None]
    m, v = predict(z.reshape(S, -1).T)
    m, v = m.reshape(n, -1), v.reshape(n, -1)
    mu = m @ weights
    # Centred second moment: E[m²] - E[m]² would cancel catastrophically.
    epi = ((m - mu[:, None]) ** 2) @ weights
    return LatentMoments(mu, v @ weights + epi, epi)


def monte_carlo(
    mean: Array, var: Array, predict: Predict, samples: int, rng: np.random.Generator
) -> LatentMoments:
    """φ̂ by sampling Ẑ (the paper's method): ``samples`` draws per cell.

    The epistemic part is the (unbiased, ddof=1) sample variance of g's means.
    """
    mean, var = check_moments(mean, var)
    n, S = mean.shape
    if samples < 2:
        raise ValueError("monte_carlo needs at least 2 samples per cell")
    z = mean[:, None, :] + np.sqrt(var)[:, None, :] * rng.standard_normal((n, samples, S))
    m, v = predict(z.reshape(-1, S))
    m, v = m.reshape(n, samples), v.reshape(n, samples)
    epi = m.var(axis=1, ddof=1)
    return LatentMoments(m.mean(axis=1), v.mean(axis=1) + epi, epi)


def hat_expectations(mu: Array, sd: Array, nodes: Array) -> Array:
    """E[h_i(Z)], Z ~ N(μ, σ²), for the hat functions of linear interpolation on
    ``nodes`` (L,), regularly spaced, the interpolant held constant beyond the ends.

    With R(a) = E[(Z − a)₊] = (μ − a) Φ((μ − a)/σ) + σ φ((μ − a)/σ), every hat is a
    second difference of R, so the expectation of the piecewise-linear interpolant of
    any tabulated function is exact: Σ_i f_i E[h_i(Z)].

    Returns
    -------
    ndarray of shape (n, L), rows summing to 1.
    """
    h = float(nodes[1] - nodes[0])
    d = (mu[:, None] - nodes[None, :]) / sd[:, None]
    R = (mu[:, None] - nodes[None, :]) * ndtr(d) + sd[:, None] * np.exp(-0.5 * d * d) / np.sqrt(
        2 * np.pi
    )
    U = np.empty_like(R)
    U[:, 1:-1] = (R[:, :-2] - 2.0 * R[:, 1:-1] + R[:, 2:]) / h
    # End hats: 1 below the first node falling to 0 at the second (and mirrored).
    U[:, 0] = 1.0 - (R[:, 0] - R[:, 1]) / h
    U[:, -1] = (R[:, -2] - R[:, -1]) / h
    return np.maximum(U, 0.0)

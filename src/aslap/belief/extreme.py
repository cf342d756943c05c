"""φ's joint posterior for one mission, by sampling, and what a ``max`` or ``min`` goal
reports from it: where the extreme is (its distribution over the cells, the most
probable cell, a credible region) and how high or low it is.

φ̂'s moments (:meth:`~aslap.belief.team.TeamBelief.mapped`) are cell by cell; the
extreme of a field is a property of the whole field at once, so it needs joint draws:

1. Ẑ: each observable field's posterior at every water cell jointly, Ẑ_t ~ N(μ_t, Σ_t),
   Σ_t the field's own posterior covariance (:func:`field_covariance`); the fields are
   independent, as the belief keeps them (one GP each).
2. g: each joint draw of Ẑ pushed through g cell by cell, φ = m_g(Ẑ) + √v_g(Ẑ)·ε with ε
   independent per cell and per draw: g's own variance is white (its fitted noise) plus
   its regression's uncertainty, which the belief treats cell by cell too.
3. δ (``discrepancy = "survey"``): g's error drawn jointly over the cells from its
   posterior (δ = s·u, u's GP given the latent readings; :mod:`aslap.belief.discrepancy`),
   with δ's mean and variance at each cell exactly those φ̂ reports. Only the share of
   g's white noise δ does not carry stays independent per cell, as
   :meth:`~aslap.belief.discrepancy.Discrepancy.parts` splits it.

So the draws' means and variances at each cell are φ̂'s (to Monte Carlo error and to g's
variance being clamped at its noise per draw rather than on average).

Joint Gaussian draws are L ε with L the lower Cholesky factor of the covariance plus
jitter: a smooth kernel's posterior covariance over a grid is numerically singular, so
the jitter escalates over 0, 1e-10, 1e-8 and 1e-6 of the covariance's mean variance (a
NumericalError beyond): at most a millionth of the variance added, independent per cell.
Costs O(B·n²) memory for the field's covariance rows and O(n³) for its factor: meant for
one mission's belief on a lake's grid (Lac Hertel: 455 cells, a few milliseconds).

Written by hand: no library samples a field seen through a learned g.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_triangular

from aslap.belief.fields import FieldPosterior
from aslap.belief.team import TeamBelief
from aslap.errors import NumericalError
from aslap.gp.incremental import cholesky_with_jitter
from aslap.gp.kernels import RBF
from aslap.gp.sites import Sites
from aslap.world.scenario import World

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

_NO_X = np.zeros((0, 2))


def gaussian_draws(cov: Array, draws: int, rng: np.random.Generator, what: str) -> Array:
    """``draws`` zero-mean joint draws with covariance ``cov`` (k, k): (draws, k).

    L ε, L the lower Cholesky factor of cov + jitter·v̄·I with the jitter escalating over
    0, 1e-10, 1e-8 and 1e-6 while a pivot falls below 1e-12·v̄ (v̄ the mean variance);
    a NumericalError naming ``what`` beyond. A covariance of zeros draws zeros."""
    cov = np.asarray(cov, dtype=np.float64)
    k = len(cov)
    if cov.shape != (k, k):
        raise ValueError(f"{what} must be square (k, k), got {cov.shape}")
    scale = float(np.mean(np.diag(cov))) if k else 0.0
    if not scale > 0.0:
        return np.zeros((draws, k))
    try:
        L, _ = cholesky_with_jitter(cov, np.zeros(k), np.full(k, scale), 0, _NO_X)
    except NumericalError:
        raise NumericalError(
            f"{what} ({k}×{k}) is not positive definite even with jitter 1e-6 of its mean variance"
        ) from None
    return rng.standard_normal((draws, k)) @ L.T


def field_covariance(field: FieldPosterior, b: int) -> Array:
    """Mission b's posterior covariance of one field at every water cell, (n, n): the
    field's cross-covariance with every cell as a site, symmetrised, with any variance
    it lacks on the diagonal added there (the sparse form's covariance through its
    inducing cells leaves out its FITC residual, independent per cell), so that its
    diagonal is the field's own ``var[b]``."""
    B, n = field.var.shape
    every = Sites.at(np.broadcast_to(np.arange(n, dtype=np.int64), (B, n)))
    cov = field.cross_covariance(every)[b]
    cov = 0.5 * (cov + cov.T)
    d = np.arange(n)
    cov[d, d] += np.maximum(field.var[b] - cov[d, d], 0.0)
    return cov


def sample_fields(belief: TeamBelief, b: int, draws: int, rng: np.random.Generator) -> Array:
    """Joint draws of Ẑ at every water cell of mission b, (draws, S, n), normalised: each
    field from its own posterior (:func:`field_covariance`), the fields independent."""
    _check(belief, b, draws)
    out = np.empty((draws, belief.team.n_sensors, belief.world.grid.n_cells))
    for t, f in enumerate(belief.fields):
        name = belief.team.names[t]
        cov = field_covariance(f, b)
        out[:, t] = f.mean[b] + gaussian_draws(cov, draws, rng, f"{name}'s posterior covariance")
    return out


def latent_draws(
    belief: TeamBelief, b: int, zdraws: Array, rng: np.random.Generator, white: bool = True
) -> Array:
    """φ for joint draws of Ẑ ``zdraws`` (draws, S, n) of mission b: (draws, n),
    normalised. Each draw through g cell by cell with g's own variance as independent
    noise; with δ (``belief.discrepancy``), δ's joint posterior draw added instead of
    the share of g's variance δ carries (module docstring). ``rng`` draws g's noise
    (draws, n), then δ (draws, n): the same generator state gives the same noise for
    other Ẑ draws (common random numbers for comparing what-ifs).

    ``white=False``: the field without g's white noise (a point reading's scatter, which
    the lake's field itself does not have): where the field's extreme is and its value,
    rather than where one reading would read highest. Independent noise per cell
    spreads the argmax distribution and biases the extreme's value outwards."""
    zdraws = np.asarray(zdraws, dtype=np.float64)
    S, n = belief.team.n_sensors, belief.world.grid.n_cells
    if zdraws.ndim != 3 or zdraws.shape[1:] != (S, n):
        raise ValueError(f"Ẑ's draws must have shape (draws, {S}, {n}), got {zdraws.shape}")
    _check(belief, b, len(zdraws))
    D = len(zdraws)
    m, v = belief.world.latent_map.predict_fast(zdraws.transpose(0, 2, 1).reshape(-1, S))
    m, v = m.reshape(D, n), v.reshape(D, n)
    noise = rng.standard_normal((D, n))
    drop = 0.0 if white else belief.world.latent_map.noise  # g's white noise, left out
    if belief.discrepancy is None:
        return m + np.sqrt(np.maximum(v - drop, 0.0)) * noise
    mean, cov, rest = _delta(belief, b)
    delta = mean + gaussian_draws(cov, D, rng, "δ's posterior covariance")
    return m + np.sqrt(np.maximum(rest - drop, 0.0)) * noise + delta


def sample_latent(
    belief: TeamBelief, b: int, draws: int, rng: np.random.Generator, white: bool = True
) -> Array:
    """Joint posterior draws of φ at every water cell of mission b: (draws, n),
    normalised (the module docstring: Ẑ jointly, through g, δ jointly; ``white``: with
    g's white noise, :func:`latent_draws`). All the randomness comes from ``rng``."""
    return latent_draws(belief, b, sample_fields(belief, b, draws, rng), rng, white)


def _delta(belief: TeamBelief, b: int) -> tuple[Array, Array, Array]:
    """Mission b's δ at every cell: its posterior mean (n,) and joint covariance (n, n),
    s s' times u's GP posterior covariance given the latent readings (R&W eq. 2.24)
    with the variance φ̂ reports for δ on its diagonal; and the variance of g's white
    noise outside δ (n,)."""
    disc = belief.discrepancy
    now = belief.latent().everywhere()
    mean, var, base = disc.posterior(b, now)
    v, ls = disc.hyper[b]
    X, _, nu, scale2, _ = disc.readings(b, now)
    kernel = RBF(float(v), float(ls))
    K = kernel(disc.centres, disc.centres)
    if len(X):
        L, _ = cholesky_with_jitter(kernel(X, X), nu, np.full(len(X), float(v)), 0, X)
        W = solve_triangular(L, kernel(X, disc.centres), lower=True, check_finite=False)
        K -= W.T @ W
    s = np.sqrt(scale2)
    cov = s[:, None] * K * s[None, :]
    cov = 0.5 * (cov + cov.T)
    d = np.arange(len(cov))
    cov[d, d] = var
    return mean, cov, np.maximum(base - now.epistemic[b], 0.0)


def _check(belief: TeamBelief, b: int, draws: int) -> None:
    if not 0 <= b < belief.batch:
        raise ValueError(f"mission b must be in 0..{belief.batch - 1}, got {b}")
    if draws < 1:
        raise ValueError(f"draws must be at least 1, got {draws}")


# ---------------------------------------------------------------------- the extreme's summary
def extreme_cells(samples: Array, upper: bool) -> IntArray:
    """Each draw's extreme cell (draws,): its argmax (``upper``) or argmin."""
    samples = _samples(samples)
    return np.argmax(samples, axis=1) if upper else np.argmin(samples, axis=1)


def extreme_distribution(samples: Array, upper: bool) -> Array:
    """The distribution over cells of where the extreme is, (n,): the share of the
    draws (draws, n) whose maximum (``upper``) or minimum lies at each cell."""
    samples = _samples(samples)
    counts = np.bincount(extreme_cells(samples, upper), minlength=samples.shape[1])
    return counts / len(samples)


def entropy(p: Array) -> float:
    """−Σ p log p in nats of a distribution p (…); 0 log 0 = 0."""
    p = np.asarray(p, dtype=np.float64).ravel()
    q = p[p > 0]
    return float(-(q * np.log(q)).sum())


def credible_cells(p: Array, mass: float = 0.9) -> IntArray:
    """The smallest set of cells whose probabilities p (n,) sum to at least ``mass``,
    most probable first (ties by cell index), as cell indices. Sums short of ``mass``
    by no more than 1e-12 count as reaching it (p from counts)."""
    if not 0.0 < mass <= 1.0:
        raise ValueError(f"mass must be in (0, 1], got {mass}")
    p = np.asarray(p, dtype=np.float64)
    order = np.argsort(-p, kind="stable")
    cum = np.cumsum(p[order])
    k = int(np.searchsorted(cum, mass - 1e-12, side="left")) + 1
    return order[: min(k, len(p))]


def extreme_summary(
    world: World, samples: Array, upper: bool, mass: float = 0.9, mean: Array | None = None
) -> dict:
    """What a ``max`` (``upper``) or ``min`` goal reports from joint draws of φ.

    Parameters
    ----------
    world : World
    samples : ndarray of shape (draws, n)
        Joint draws of φ at every water cell, normalised (:func:`sample_latent`).
    upper : bool
        The maximum (True) or the minimum.
    mass : float
        The credible region's probability and the value interval's (its quantiles
        (1 − mass)/2 and (1 + mass)/2: 5 % and 95 % for 0.9).
    mean : ndarray of shape (n,), optional
        φ̂'s mean as mapped, whose extreme the metrics score; default the draws' mean.

    Returns
    -------
    dict
        ``probability`` (n,): where the extreme is, by draws; ``mean_cell``: the
        mean's extreme cell (the estimate the metrics score) and ``mean_xy`` its centre
        (metres); ``mode_cell``, ``mode_xy`` and ``mode_probability``: the most probable
        cell; ``region`` (cells, most probable first), ``region_mass`` and
        ``region_area_m2``: the credible region; ``value_low``, ``value_median`` and
        ``value_high``: quantiles of the draws' extreme value in the latent's physical
        units; ``entropy``: of ``probability``, nats; ``draws``; ``mass``.
    """
    samples = _samples(samples)
    n = world.grid.n_cells
    if samples.shape[1] != n:
        raise ValueError(f"samples must have shape (draws, {n}), got {samples.shape}")
    counts = np.bincount(extreme_cells(samples, upper), minlength=n)
    p = counts / len(samples)
    mean = samples.mean(axis=0) if mean is None else np.asarray(mean, dtype=np.float64)
    if mean.shape != (n,):
        raise ValueError(f"mean must have shape ({n},), got {mean.shape}")
    region = credible_cells(p, mass)
    centres = world.grid.centres
    at = int(np.argmax(mean) if upper else np.argmin(mean))
    mode = int(np.argmax(p))
    values = samples.max(axis=1) if upper else samples.min(axis=1)
    q = np.quantile(values, [(1.0 - mass) / 2.0, 0.5, (1.0 + mass) / 2.0])
    low, median, high = world.scalers[world.latent].inverse(q).tolist()
    dx, dy = world.grid.cell
    return {
        "probability": p,
        "mean_cell": at,
        "mean_xy": tuple(centres[at].tolist()),
        "mode_cell": mode,
        "mode_xy": tuple(centres[mode].tolist()),
        "mode_probability": float(p[mode]),
        "region": region,
        "region_mass": float(counts[region].sum() / len(samples)),  # exact for counts
        "region_area_m2": float(len(region) * dx * dy),
        "value_low": low,
        "value_median": median,
        "value_high": high,
        "entropy": entropy(p),
        "draws": len(samples),
        "mass": float(mass),
    }


def _samples(samples: Array) -> Array:
    samples = np.asarray(samples, dtype=np.float64)
    if samples.ndim != 2 or not len(samples) or not samples.shape[1]:
        raise ValueError(f"samples must have shape (draws, n) with both ≥ 1, got {samples.shape}")
    return samples

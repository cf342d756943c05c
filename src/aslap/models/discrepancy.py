"""δ: the spatial discrepancy of g, φ(x) = g(Z(x)) + δ(x).

g (:mod:`aslap.models.latent_map`) maps the observables to the latent the same way
everywhere; what it gets wrong at a place is shared by nearby places. δ is that error,
a zero-mean GP over the water with a squared-exponential kernel of variance σ_δ² and
length scale ℓ_δ (metres), in normalised latent units. Everything here is closed form
or a small deterministic search:

* :func:`survey_discrepancy`: δ's prior from the survey, from g's spatially held-out
  residuals (the part of g's error a new place would show).
* :func:`map_discrepancy`: σ_δ² and ℓ_δ re-estimated from a mission day's latent
  readings (maximum a posteriori under the survey's prior).
* :func:`posterior`, :func:`variance_fall`: δ's GP posterior at the cells, and what one
  more latent reading at a candidate cell would take off its summed variance (the value
  a planner places latent samples by).

Shapes: ``k`` latent readings, ``n`` cells, ``c`` candidate cells, ``m`` survey samples,
``S`` observables.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import LinAlgError, cho_factor, cho_solve, solve_triangular
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from aslap.errors import NumericalError
from aslap.gp.fit import fit_gp
from aslap.gp.kernels import RBF
from aslap.models.latent_map import LatentMap

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

# map_discrepancy's grid: nodes per parameter, and its half-width in prior log-sds.
_GRID = 41
_GRID_SDS = 3.0
# Kernel values below this are set to 0 before the grid's eigendecompositions.
_NEGLIGIBLE = 1e-100
# Jitter (× σ_δ²) added, in turn, to a covariance whose Cholesky factorisation fails.
_JITTERS = (0.0, 1e-10, 1e-8, 1e-6)
# variance_fall works through the candidates this many at a time (an (n, chunk) block).
_CHUNK = 256


@dataclass(frozen=True)
class DiscrepancyPrior:
    """Log-normal priors of δ's hyperparameters.

    log σ_δ² ~ N(log ``variance``, ``variance_log_sd``²) and
    log ℓ_δ ~ N(log ``length_scale``, ``length_log_sd``²), independent: ``variance``
    and ``length_scale`` are the medians.

    Attributes
    ----------
    variance : float
        σ_δ², normalised latent units squared.
    length_scale : float
        ℓ_δ, metres.
    variance_log_sd : float
        Standard deviation of log σ_δ².
    length_log_sd : float
        Standard deviation of log ℓ_δ.
    source : str
        Where the prior came from, for people.
    white : float
        The white part of the held-out residuals (g's own noise as the survey shows it
        away from where g was fitted; 0 when unknown).
    """

    variance: float
    length_scale: float
    variance_log_sd: float
    length_log_sd: float
    source: str
    white: float = 0.0

    def __post_init__(self) -> None:
        for name in ("variance", "length_scale", "variance_log_sd", "length_log_sd"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(
                    f"DiscrepancyPrior.{name} must be positive and finite, got {value}"
                )

    def to_dict(self) -> dict:
        """JSON-ready; :meth:`from_dict` rebuilds it exactly (floats round-trip)."""
        return {
            "variance": float(self.variance),
            "length_scale": float(self.length_scale),
            "variance_log_sd": float(self.variance_log_sd),
            "length_log_sd": float(self.length_log_sd),
            "source": str(self.source),
            "white": float(self.white),
        }

    @classmethod
    def from_dict(cls, d: dict) -> DiscrepancyPrior:
        return cls(
            float(d["variance"]),
            float(d["length_scale"]),
            float(d["variance_log_sd"]),
            float(d["length_log_sd"]),
            str(d["source"]),
            float(d.get("white", 0.0)),
        )


def survey_discrepancy(
    xy: Array,
    Z: Array,
    phi: Array,
    rng: np.random.Generator,
    blocks: int = 5,
    max_points: int = 400,
    *,
    variance_log_sd: float = 1.5,
    length_log_sd: float = 0.75,
) -> DiscrepancyPrior:
    """δ's prior from the survey: a spatial GP fitted to g's held-out residuals.

    1. The samples are split into ``blocks`` strips of equal count along the survey's
       longer extent (the ``halves`` fit split of :mod:`aslap.world.splits` is the
       case ``blocks = 2``). Strips, not random folds: a sample's neighbours along the
       track share its δ, and g fitted on them would learn it; g fitted on the other
       strips has not seen the place, as on a mission day.
    2. For each strip, g (:class:`LatentMap`, ``max_points``) is fitted on the others and
       predicts it: residuals r = φ − m_g(Z) at every sample.
    3. A GP, squared exponential (σ_δ², ℓ_δ) plus white noise, is fitted to r by maximum
       likelihood (:func:`aslap.gp.fit.fit_gp`) on a seeded subset of at most
       ``max_points`` residuals. The white part is g's aleatoric noise (sensor noise,
       what varies below the scale the subset resolves), not δ; σ_δ² is the kernel's
       variance.

    ℓ_δ is bounded below by twice the median nearest-neighbour spacing of the fitted
    subset: correlation over shorter distances is seen by almost no pair of it, so it
    cannot be told apart from the white noise (and a planner could not use it). Where
    the median spacing is zero (repeated positions) the floor is the extent / 500.

    The log-sds' defaults let a few readings overrule the prior. For k readings a few
    length scales apart, log N(r | 0, σ²I + ν) has curvature about k/2 in log σ²
    (Fisher information of a variance); the prior's is 1/1.5² ≈ 0.44, so two readings
    already weigh twice the prior, and ±3 sds span a factor e^4.5 ≈ 90 either way. ℓ_δ
    is seen only through pairs of readings closer than a few ℓ_δ, fewer than the
    readings, so its prior is tighter: 0.75 (a factor 2.1 per sd, 9.5 at 3 sds).

    Parameters
    ----------
    xy : ndarray of shape (m, 2)
        Sample positions, metres.
    Z : ndarray of shape (m, S)
        Normalised observables.
    phi : ndarray of shape (m,)
        Normalised latent.
    rng : numpy.random.Generator
        g's training subsets and the residuals' subset.
    blocks : int
        Number of strips (≥ 2).
    max_points : int
        Largest training set of each g and of the residuals' fit.
    variance_log_sd, length_log_sd : float
        The prior's log-sds (see above).

    Returns
    -------
    DiscrepancyPrior
    """
    xy = np.asarray(xy, dtype=np.float64)
    Z = np.asarray(Z, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    m = len(phi)
    if xy.shape != (m, 2) or Z.ndim != 2 or len(Z) != m or phi.ndim != 1:
        raise ValueError(
            f"expected xy (m, 2), Z (m, S), phi (m,); got {xy.shape}, {Z.shape}, {phi.shape}"
        )
    if blocks < 2 or m < 10 * blocks:
        raise ValueError(f"need blocks >= 2 and at least 10 samples per block; got {blocks}, m={m}")
    axis = int(np.argmax(np.ptp(xy, axis=0)))
    rank = np.empty(m, dtype=np.int64)
    rank[np.argsort(xy[:, axis], kind="stable")] = np.arange(m)
    block = rank * blocks // m
    residual = np.empty(m)
    for b in range(blocks):
        held = block == b
        g = LatentMap(max_points=max_points, tabulate=False).fit(Z[~held], phi[~held], rng)
        residual[held] = phi[held] - g.predict(Z[held])[0]

    keep = np.arange(m)
    if m > max_points:
        keep = np.sort(rng.choice(m, max_points, replace=False))
    pos, r = xy[keep], residual[keep]
    extent = float(np.ptp(xy[:, axis]))
    spacing = float(np.median(cKDTree(pos).query(pos, k=2)[0][:, 1]))
    floor = 2.0 * spacing if spacing > 0 else extent / 500.0
    high = 5.0 * extent
    model = fit_gp(
        pos,
        r,
        rng,
        length_scale=float(np.clip(extent / 10.0, floor, high)),
        length_bounds=(floor, high),
        max_points=max_points,
    )
    return DiscrepancyPrior(
        variance=float(model.kernel.amplitude),
        length_scale=float(model.kernel.length_scale),
        variance_log_sd=variance_log_sd,
        length_log_sd=length_log_sd,
        source=(
            f"survey: g's residuals held out in {blocks} strips along {'xy'[axis]}, "
            f"GP fit on {len(keep)} of {m} samples (white noise {model.noise:.3g}, "
            f"length floor {floor:.3g} m)"
        ),
        white=float(model.noise),
    )


def map_discrepancy(
    prior: DiscrepancyPrior, X: Array, r: Array, noise: Array
) -> tuple[float, float]:
    """σ_δ² and ℓ_δ from k latent readings' residuals, maximum a posteriori.

    Maximises, over u = (log σ², log ℓ),
    log N(r | 0, σ² K_ℓ + diag(noise)) − ½ Σ ((u − u₀) / s)², the prior a normal density
    of the logs (so that without readings the answer is the prior's median). The
    search is deterministic: a 41 × 41 grid over ±3 prior sds, then L-BFGS-B with the
    exact gradient from the best node, bounded to the grid.

    Parameters
    ----------
    prior : DiscrepancyPrior
    X : ndarray of shape (k, 2)
        Reading positions, metres.
    r : ndarray of shape (k,)
        Residuals φ − g of the readings, normalised units.
    noise : ndarray of shape (k,)
        Each residual's known noise variance (> 0).

    Returns
    -------
    variance, length_scale : float
        σ_δ² and ℓ_δ (metres).
    """
    X, r, noise = _readings(X, r, noise)
    if len(r) == 0:
        return prior.variance, prior.length_scale
    centre = np.array([np.log(prior.variance), np.log(prior.length_scale)])
    sd = np.array([prior.variance_log_sd, prior.length_log_sd])
    steps = np.linspace(-_GRID_SDS, _GRID_SDS, _GRID)
    log_var = centre[0] + sd[0] * steps
    log_ls = centre[1] + sd[1] * steps
    d2 = ((X[:, None, :] - X[None, :, :]) ** 2).sum(-1)

    # The grid, one eigendecomposition per ℓ: with D = diag(noise) and
    # D^-½ K_ℓ D^-½ = U Λ Uᵀ, σ²K_ℓ + D = D^½ U (σ²Λ + I) Uᵀ D^½, so for every σ²
    # log|C| = Σ log ν + Σ log(1 + σ²λ) and rᵀC⁻¹r = Σ b² / (1 + σ²λ), b = Uᵀ D^-½ r.
    w = 1.0 / np.sqrt(noise)
    K1 = np.exp(-0.5 * d2[None] / np.exp(2.0 * log_ls)[:, None, None])
    # Subnormal entries (readings hundreds of ℓ apart) can stop LAPACK's eigensolver
    # from converging; entries this small change no eigenvalue in float64.
    K1[K1 < _NEGLIGIBLE] = 0.0
    A = K1 * np.outer(w, w)
    lam, U = np.linalg.eigh(A)  # (G, k), (G, k, k)
    lam = np.maximum(lam, 0.0)
    b2 = np.einsum("gij,i->gj", U, w * r) ** 2
    s2 = np.exp(log_var)[:, None, None]  # (G_var, 1, 1) against (G_ls, k)
    denom = 1.0 + s2 * lam[None]
    loglik = -0.5 * ((b2[None] / denom).sum(-1) + np.log(denom).sum(-1))  # (G_var, G_ls)
    logprior = -0.5 * (steps[:, None] ** 2 + steps[None, :] ** 2)
    score = loglik + logprior
    i, j = np.unravel_index(int(np.argmax(score)), score.shape)
    start = np.array([log_var[i], log_ls[j]])

    def negative(u: Array) -> tuple[float, Array]:
        value, grad = _log_likelihood(u, d2, r, noise)
        z = (u - centre) / sd
        return -(value - 0.5 * float(z @ z)), -(grad - z / sd)

    bounds = [(log_var[0], log_var[-1]), (log_ls[0], log_ls[-1])]
    best = minimize(negative, start, jac=True, method="L-BFGS-B", bounds=bounds)
    u = best.x if best.fun <= negative(start)[0] else start
    return float(np.exp(u[0])), float(np.exp(u[1]))


def posterior(
    variance: float, length_scale: float, X: Array, r: Array, noise: Array, cells: Array
) -> tuple[Array, Array]:
    """δ's GP posterior at the cell centres given k residual readings.

    R&W Alg. 2.1: L = chol(σ²K_XX + diag(noise)), mean = K_*X L⁻ᵀL⁻¹ r,
    var = σ² − |L⁻¹ K_X*|² (clipped at 0).

    Parameters
    ----------
    variance, length_scale : float
        σ_δ² and ℓ_δ (metres).
    X : ndarray of shape (k, 2)
    r : ndarray of shape (k,)
    noise : ndarray of shape (k,)
        Each reading's noise variance (> 0).
    cells : ndarray of shape (n, 2)
        Cell centres, metres.

    Returns
    -------
    mean, var : ndarray of shape (n,)
    """
    X, r, noise = _readings(X, r, noise)
    cells = _points(cells, "cells")
    if len(r) == 0:
        return np.zeros(len(cells)), np.full(len(cells), float(variance))
    kernel = RBF(float(variance), float(length_scale))
    factor = _factor(kernel(X, X), noise, kernel.amplitude)
    Kxs = kernel(X, cells)
    mean = Kxs.T @ cho_solve(factor, r)  # line 3–4
    v = solve_triangular(factor[0], Kxs, lower=True, check_finite=False)  # line 5
    return mean, np.maximum(variance - (v * v).sum(axis=0), 0.0)  # line 6


def variance_fall(
    variance: float,
    length_scale: float,
    X: Array,
    noise: Array,
    cells: Array,
    candidates: IntArray,
    candidate_noise: Array,
    weights: Array | None = None,
) -> Array:
    """For each candidate cell, the fall of δ's posterior variance summed over all cells
    if one more reading, of noise ``candidate_noise``, were taken there.

    With C the posterior covariance given the k readings, one reading at c of noise ν
    lowers var(x) by C(x, c)² / (C(c, c) + ν); the value is Σ_x of that over the cells.

    Parameters
    ----------
    variance, length_scale : float
        σ_δ² and ℓ_δ (metres).
    X : ndarray of shape (k, 2)
        Positions of the readings taken.
    noise : ndarray of shape (k,)
        Their noise variances (> 0).
    cells : ndarray of shape (n, 2)
        Cell centres, metres.
    candidates : ndarray of shape (c,)
        Indices into ``cells``.
    candidate_noise : ndarray of shape (c,)
        Noise variance of a reading at each candidate (> 0).

    weights : ndarray of shape (n,), optional
        Each cell's weight in the sum (default 1): the squared scale of a δ = s·u whose
        unit part u this is, so that the fall is δ's.

    Returns
    -------
    ndarray of shape (c,)
    """
    X, _, noise = _readings(X, None, noise)
    cells = _points(cells, "cells")
    candidates = np.asarray(candidates, dtype=np.int64)
    candidate_noise = np.asarray(candidate_noise, dtype=np.float64)
    if candidates.ndim != 1 or candidate_noise.shape != candidates.shape:
        raise ValueError(
            f"expected candidates (c,) and candidate_noise (c,), got {candidates.shape}, "
            f"{candidate_noise.shape}"
        )
    if len(candidates) and (candidates.min() < 0 or candidates.max() >= len(cells)):
        raise ValueError(f"candidates must index the {len(cells)} cells")
    if not (np.isfinite(candidate_noise).all() and (candidate_noise > 0).all()):
        raise ValueError("candidate_noise must be positive and finite")
    kernel = RBF(float(variance), float(length_scale))
    W = None
    if len(X):
        factor = _factor(kernel(X, X), noise, kernel.amplitude)
        W = solve_triangular(factor[0], kernel(X, cells), lower=True, check_finite=False)
    out = np.empty(len(candidates))
    for start in range(0, len(candidates), _CHUNK):
        idx = candidates[start : start + _CHUNK]
        C = kernel(cells, cells[idx])  # (n, chunk): prior covariance with the candidates
        if W is not None:
            C -= W.T @ W[:, idx]
        v = np.maximum(C[idx, np.arange(len(idx))], 0.0)
        CC = C * C if weights is None else C * C * weights[:, None]
        out[start : start + _CHUNK] = CC.sum(axis=0) / (v + candidate_noise[start : start + _CHUNK])
    return out


def _log_likelihood(u: Array, d2: Array, r: Array, noise: Array) -> tuple[float, Array]:
    """log N(r | 0, σ²K_ℓ + diag(noise)) at u = (log σ², log ℓ), and its gradient in u
    (R&W eq. 5.9: ½ αᵀ ∂C α − ½ tr(C⁻¹ ∂C))."""
    s2, ls = np.exp(u)
    S = s2 * np.exp(-0.5 * d2 / ls**2)  # ∂C/∂log σ²
    factor = _factor(S, noise, s2)
    alpha = cho_solve(factor, r, check_finite=False)
    Cinv = cho_solve(factor, np.eye(len(r)), check_finite=False)
    logdet = 2.0 * np.log(np.diag(factor[0])).sum()
    value = -0.5 * (r @ alpha + logdet + len(r) * np.log(2.0 * np.pi))
    inner = np.outer(alpha, alpha) - Cinv
    dls = S * d2 / ls**2  # ∂C/∂log ℓ
    grad = 0.5 * np.array([(inner * S).sum(), (inner * dls).sum()])
    return float(value), grad


def _factor(K: Array, noise: Array, variance: float) -> tuple[Array, bool]:
    """cho_factor (lower) of K + diag(noise), adding escalating jitter (× ``variance``,
    σ_δ²) if it fails."""
    for jitter in _JITTERS:
        C = K.copy()
        C[np.diag_indices_from(C)] += noise + jitter * variance
        try:
            return cho_factor(C, lower=True, check_finite=False)
        except LinAlgError:
            continue
    raise NumericalError(
        f"δ's covariance of {len(K)} readings is not positive definite even with jitter "
        f"{_JITTERS[-1]:g}·σ_δ²"
    )


def _points(P: Array, name: str) -> Array:
    """Positions as float64 of shape (·, 2), or ValueError naming ``name``."""
    P = np.asarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 2:
        raise ValueError(f"{name} must have shape ({name[0]}, 2), got {P.shape}")
    return P


def _readings(X: Array, r: Array | None, noise: Array) -> tuple[Array, Array, Array]:
    """Readings' positions (k, 2), residuals (k,) (zeros where ``r`` is None) and noise
    variances (k,), checked."""
    X = np.asarray(X, dtype=np.float64)
    X = X.reshape(0, 2) if X.size == 0 else _points(X, "X")
    k = len(X)
    r = np.zeros(k) if r is None else np.asarray(r, dtype=np.float64)
    r = r.reshape(0) if r.size == 0 else r
    noise = np.asarray(noise, dtype=np.float64)
    noise = noise.reshape(0) if noise.size == 0 else noise
    if r.shape != (k,) or noise.shape != (k,):
        raise ValueError(
            f"expected X (k, 2), r (k,), noise (k,); got {X.shape}, {r.shape}, {noise.shape}"
        )
    if not (np.isfinite(noise).all() and (noise > 0).all()):
        raise ValueError("noise variances must be positive and finite")
    if not (np.isfinite(X).all() and np.isfinite(r).all()):
        raise ValueError("X and r must be finite")
    return X, r, noise

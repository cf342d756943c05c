"""Online re-estimation of a field's GP hyperparameters, with the survey as the prior.

The survey's :class:`~aslap.gp.fit.SpatialModel` was fitted offline on last season's
samples; on mission day the field's mean μ, amplitude σ_f², length scale ℓ and reading
noise σ_n² may differ. :func:`map_refit` re-estimates them from the team's own readings
as a maximum a posteriori (MAP) fit under :class:`KernelPrior`, a prior centred on the
survey's values, inside a box of bounds; :func:`calibration_pvalue` tests whether the
readings since the last refit are explained by the current belief; :class:`RefitRule`
turns the two into a decision.

MAP objective (minimised), with θ = (log σ_f², log ℓ, log σ_n²) and K_θ = k_θ(X, X) + σ_n² I:

    J(μ, θ) = ½ (y − μ1)ᵀ K_θ⁻¹ (y − μ1) + ½ log|K_θ| + (m/2) log 2π     (R&W eq. 2.30)
              + Σ_j [½ ((θ_j − c_j)/s)² + log s + ½ log 2π]               (log-normal priors)
              + ½ ((μ − μ₀)/τ)² + log τ + ½ log 2π                         (normal prior)

that is −log p(y, θ, μ) with θ's density taken in log coordinates (the mode of a
log-normal is then at its median c_j, the survey's value, not at e^{c_j − s²}).

The mean is profiled out: for fixed θ, J is a concave-up quadratic in μ whose minimiser
is the generalised least-squares estimate shrunk towards the prior,

    μ̂(θ) = (1ᵀK⁻¹y + μ₀/τ²) / (1ᵀK⁻¹1 + 1/τ²),

clipped to the mean's bounds. Minimising J(μ̂(θ), θ) over θ alone gives the joint minimum
(of a three-dimensional search instead of four, with no poorly scaled μ direction), and
by the envelope theorem its gradient is ∂J/∂θ at μ = μ̂: with α = K⁻¹(y − μ̂1) and
W = K⁻¹ − ααᵀ, ∂J/∂θ_j = ½ tr(W ∂K/∂θ_j) + (θ_j − c_j)/s² (R&W eq. 5.9), where
∂K/∂log σ_f² = K_f, ∂K/∂log ℓ = K_f ∘ D²/ℓ² and ∂K/∂log σ_n² = σ_n² I (D² the squared
distances). L-BFGS-B uses that analytic gradient and starts from the prior's centre, so a
refit is deterministic.

Refit rule (:class:`RefitRule`). Readings are buffered after each refit; the caller keeps
the buffered readings' residuals against the belief's predictive mean made *before* each
reading was conditioned on, and their predictive variances (reading noise included), and
tests them with :func:`calibration_pvalue`. A refit is due

* when at least ``every`` readings are buffered **and** the test rejects at ``alpha``:
  fewer readings would test too little (k = 20 standardised residuals detect a 3× variance
  inflation about 83 % of the time at α = 0.01, a mean shift of 1 sd about 95 %), and a
  refit from a few readings would hardly move the MAP away from the prior anyway;
  as more readings buffer, k grows and so does the test's power, so a drift too small to
  show at k = 20 is caught a few dozen readings later;
* or when ``max_every`` readings are buffered, whatever the test says: the test checks
  only the predictive distribution's first two moments, so a wrong length scale that
  leaves them nearly right would otherwise never be refitted, and the MAP with many
  more readings is simply a better estimate.

Testing again at every new reading inflates the false-refit rate above ``alpha`` (the
tests overlap); a needless refit only costs its compute (well under a second) and, the
prior still holding, moves the hyperparameters little, whereas a missed change leaves
the belief miscalibrated, so the rule leans towards refitting.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_solve
from scipy.linalg.lapack import dpotri
from scipy.optimize import minimize
from scipy.special import chdtr, chdtrc, ndtr

from aslap.errors import NumericalError
from aslap.gp.fit import SpatialModel
from aslap.gp.incremental import cholesky_with_jitter
from aslap.gp.kernels import RBF

Array = NDArray[np.float64]

_LOG_2PI = math.log(2.0 * math.pi)
# The hyperparameters in the order of the search vector θ (the mean is profiled).
_NAMES = ("amplitude", "length_scale", "noise")


@dataclass(frozen=True)
class KernelPrior:
    """Prior on a field's GP hyperparameters, and the box they are searched in.

    log σ_f², log ℓ, log σ_n² ~ N(log centre, ``log_sd``²) independently (log-normal
    priors on the positive hyperparameters), μ ~ N(``mean``, ``mean_sd``²).

    Bounds (see :meth:`bounds`): amplitude and length scale within ×/÷ ``bound_factor``
    of their centres; the noise within ×/÷ ``bound_factor`` of its centre but never below
    ``noise_min`` nor a sensor-noise floor given to :meth:`bounds`; the mean within
    ``mean_bound_sds`` prior standard deviations of its centre. The defaults, ×/÷ 20 and
    ±6 sds, are the same width in prior sds for the log-hyperparameters (log 20 ≈ 3.0 =
    6 · 0.5): a value the data can reach only 6 sds out in the prior is already a
    different field, and the bound keeps a few degenerate readings (all equal, all far
    apart) from sending ℓ or σ_f² to 0 or ∞.

    Attributes
    ----------
    mean : float
        Centre μ₀ of the prior on the constant mean (field units).
    mean_sd : float
        Its standard deviation τ.
    amplitude : float
        Centre of the prior on σ_f² (field units squared).
    length_scale : float
        Centre of the prior on the isotropic ℓ (metres).
    noise : float
        Centre of the prior on the reading noise σ_n² (field units squared).
    log_sd : float
        Standard deviation s of each of log σ_f², log ℓ, log σ_n² (:meth:`around`: 0.5).
    bound_factor : float
        Amplitude, length scale and noise stay within ×/÷ this factor of their centres
        (:meth:`around`: 20).
    mean_bound_sds : float
        The mean stays within this many ``mean_sd`` of ``mean``.
    noise_min : float
        Absolute floor of the noise variance (keeps K_θ well conditioned).
    """

    mean: float
    mean_sd: float
    amplitude: float
    length_scale: float
    noise: float
    log_sd: float
    bound_factor: float
    mean_bound_sds: float = 6.0
    noise_min: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("mean_sd", "amplitude", "length_scale", "noise", "log_sd", "noise_min"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"KernelPrior.{name} must be positive and finite, got {value}")
        if not math.isfinite(self.mean):
            raise ValueError(f"KernelPrior.mean must be finite, got {self.mean}")
        if not (math.isfinite(self.bound_factor) and self.bound_factor > 1):
            raise ValueError(f"KernelPrior.bound_factor must be > 1, got {self.bound_factor}")
        if not (math.isfinite(self.mean_bound_sds) and self.mean_bound_sds > 0):
            raise ValueError(
                f"KernelPrior.mean_bound_sds must be positive, got {self.mean_bound_sds}"
            )

    @classmethod
    def around(
        cls,
        model: SpatialModel,
        log_sd: float = 0.5,
        mean_sd: float | None = None,
        bound_factor: float = 20.0,
    ) -> KernelPrior:
        """The prior centred on a survey's fitted model.

        Parameters
        ----------
        model : SpatialModel
            The survey's fit; its kernel must be isotropic (a float length scale).
        log_sd : float
            Prior sd of log σ_f², log ℓ and log σ_n² (0.5: a factor e^0.5 ≈ 1.65 is 1 sd).
        mean_sd : float or None
            Prior sd of the mean; None takes √σ_f², the field's own prior sd (a mean
            shift as large as the field's typical excursion is 1 sd).
        bound_factor : float
            See the class docstring.
        """
        ls = model.kernel.length_scale
        if np.ndim(ls) != 0:
            raise ValueError(
                "KernelPrior.around needs an isotropic kernel (a float length_scale), "
                f"got the per-dimension length scales {ls}"
            )
        amp = float(model.kernel.amplitude)
        return cls(
            mean=float(model.mean),
            mean_sd=math.sqrt(amp) if mean_sd is None else float(mean_sd),
            amplitude=amp,
            length_scale=float(ls),
            noise=float(model.noise),
            log_sd=float(log_sd),
            bound_factor=float(bound_factor),
        )

    @property
    def centre(self) -> SpatialModel:
        """The prior's mode: the survey's model."""
        return SpatialModel(RBF(self.amplitude, self.length_scale), self.noise, self.mean)

    def bounds(self, noise_floor: float | None = None) -> dict[str, tuple[float, float]]:
        """The search box: (low, high) of ``mean``, ``amplitude``, ``length_scale``,
        ``noise``.

        ``noise_floor`` (a sensor's known noise variance) raises the noise's lower bound;
        where it exceeds the upper bound the noise is pinned at the floor.
        """
        f = self.bound_factor
        noise_low = max(self.noise / f, self.noise_min)
        if noise_floor is not None:
            if not (math.isfinite(noise_floor) and noise_floor > 0):
                raise ValueError(f"noise_floor must be positive and finite, got {noise_floor}")
            noise_low = max(noise_low, float(noise_floor))
        half = self.mean_bound_sds * self.mean_sd
        return {
            "mean": (self.mean - half, self.mean + half),
            "amplitude": (self.amplitude / f, self.amplitude * f),
            "length_scale": (self.length_scale / f, self.length_scale * f),
            "noise": (noise_low, max(self.noise * f, noise_low)),
        }


@dataclass(frozen=True)
class RefitResult:
    """What :func:`map_refit` found.

    Attributes
    ----------
    model : SpatialModel
        The MAP hyperparameters (isotropic RBF).
    objective : float
        J at the MAP: −log p(y, θ, μ) in log coordinates (see the module docstring).
    iterations : int
        L-BFGS-B iterations.
    seconds : float
        Wall-clock time of the fit.
    converged : bool
        Whether L-BFGS-B reported convergence.
    at_bounds : tuple of str
        Names (``mean``, ``amplitude``, ``length_scale``, ``noise``) of the
        hyperparameters that ended on a bound of :meth:`KernelPrior.bounds`.
    """

    model: SpatialModel
    objective: float
    iterations: int
    seconds: float
    converged: bool
    at_bounds: tuple[str, ...]


def neg_log_posterior(prior: KernelPrior, model: SpatialModel, X: Array, y: Array) -> float:
    """J(μ, θ) of ``model``'s hyperparameters (the module docstring's objective).

    Parameters
    ----------
    prior : KernelPrior
    model : SpatialModel
        Hyperparameters to score; its kernel must be isotropic.
    X : ndarray of shape (m, d)
        Reading positions (metres).
    y : ndarray of shape (m,)
        Readings.

    Returns
    -------
    float
        The negative log joint density of the readings and the hyperparameters.
    """
    X, y = _readings(X, y)
    ls = model.kernel.length_scale
    if np.ndim(ls) != 0:
        raise ValueError(f"neg_log_posterior needs an isotropic kernel, got length scales {ls}")
    theta = np.log([model.kernel.amplitude, float(ls), model.noise])
    mean = float(model.mean)
    value, _, _ = _objective(theta, prior, _squared_distances(X), y, (mean, mean), X)
    return value


def map_refit(
    prior: KernelPrior, X: Array, y: Array, noise_floor: float | None = None
) -> RefitResult:
    """MAP re-estimate of μ, σ_f², ℓ and σ_n² from readings, under ``prior``.

    Parameters
    ----------
    prior : KernelPrior
        The survey's values and their uncertainty; also sets the bounds.
    X : ndarray of shape (m, d)
        Reading positions (metres), m ≥ 1, typically d = 2.
    y : ndarray of shape (m,)
        Readings (normalised field units).
    noise_floor : float or None
        Known sensor-noise variance: σ_n² is kept at or above it.

    Returns
    -------
    RefitResult
        The refitted model and the search's record. The cost is O(m³) per evaluation
        (a Cholesky factor and the inverse it gives): on one core about 6 ms for
        m = 300, and 15–20 evaluations per fit, so about 0.1 s (0.6 s for m = 600).
    """
    start = time.perf_counter()
    X, y = _readings(X, y)
    box = prior.bounds(noise_floor)
    log_box = [tuple(math.log(v) for v in box[name]) for name in _NAMES]
    centre = np.log([prior.amplitude, prior.length_scale, prior.noise])
    x0 = np.clip(centre, [lo for lo, _ in log_box], [hi for _, hi in log_box])
    d2 = _squared_distances(X)

    def fun(theta: Array) -> tuple[float, Array]:
        value, grad, _ = _objective(theta, prior, d2, y, box["mean"], X)
        return value, grad

    res = minimize(
        fun,
        x0,
        jac=True,
        method="L-BFGS-B",
        bounds=log_box,
        options={"maxiter": 200, "ftol": 1e-13, "gtol": 1e-7},
    )
    value, _, mean = _objective(res.x, prior, d2, y, box["mean"], X)
    # L-BFGS-B projects onto the box, so a bound it reached is log(b) exactly: give b
    # itself back (exp(log b) can miss it by a rounding error, outside the box).
    values = {"mean": mean}
    for name, v, (lo, hi) in zip(_NAMES, res.x, log_box, strict=True):
        low, high = box[name]
        values[name] = low if v <= lo else high if v >= hi else min(max(math.exp(v), low), high)
    at_bounds = tuple(name for name, v in values.items() if v in box[name])
    amp, ls, noise = values["amplitude"], values["length_scale"], values["noise"]
    return RefitResult(
        model=SpatialModel(RBF(amp, ls), noise, mean),
        objective=value,
        iterations=int(res.nit),
        seconds=time.perf_counter() - start,
        converged=bool(res.success),
        at_bounds=at_bounds,
    )


def calibration_pvalue(residuals: Array, variances: Array) -> float:
    """p-value of "the belief is calibrated" given new readings' predictive residuals.

    Under a calibrated belief the standardised residuals z_i = r_i / √v_i are independent
    N(0, 1) (each residual taken against the predictive mean before its reading was
    conditioned on). Two tests:

    * spread: S = Σ z_i² ~ χ²_k, two-sided p_S = 2 min(F(S), 1 − F(S)) (too large: the
      belief is overconfident; too small: underconfident);
    * bias: z̄ ~ N(0, 1/k), p_M = 2 Φ(−√k |z̄|).

    They are combined by Bonferroni, p = min(1, 2 min(p_S, p_M)): a test at level α
    rejects when either rejects at α/2, so its false-alarm rate stays at or below α
    whatever the dependence between S and z̄.

    Parameters
    ----------
    residuals : ndarray of shape (k,)
        Readings minus the belief's predictive means.
    variances : ndarray of shape (k,)
        The predictive variances, reading noise included (positive).

    Returns
    -------
    float
        The combined p-value in [0, 1].
    """
    r = np.asarray(residuals, dtype=np.float64)
    v = np.asarray(variances, dtype=np.float64)
    if r.ndim != 1 or len(r) == 0 or v.shape != r.shape:
        raise ValueError(
            "calibration_pvalue needs residuals of shape (k,), k ≥ 1, and variances of the "
            f"same shape, got {r.shape} and {v.shape}"
        )
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(v)) and np.all(v > 0)):
        raise ValueError("calibration_pvalue needs finite residuals and positive variances")
    k = len(r)
    z = r / np.sqrt(v)
    s = float(z @ z)
    # χ²_k's cdf and sf, and the normal's sf, as scipy.stats computes them (its chi2 and
    # norm call these), without importing scipy.stats (0.3 s) into fly and sessions.
    p_spread = 2.0 * min(float(chdtr(k, s)), float(chdtrc(k, s)))
    p_mean = 2.0 * float(ndtr(-math.sqrt(k) * abs(float(z.mean()))))
    return min(1.0, 2.0 * min(p_spread, p_mean))


@dataclass
class RefitRule:
    """When to refit the hyperparameters (see the module docstring for why).

    Attributes
    ----------
    every : int
        Readings to buffer before the calibration test may trigger a refit.
    alpha : float
        Level of the calibration test.
    max_every : int
        Readings after which a refit is due whatever the test says.
    """

    every: int = 20
    alpha: float = 0.01
    max_every: int = 100

    def __post_init__(self) -> None:
        if not (1 <= self.every <= self.max_every):
            raise ValueError(
                f"RefitRule needs 1 ≤ every ≤ max_every, got every={self.every}, "
                f"max_every={self.max_every}"
            )
        if not (0.0 < self.alpha < 1.0):
            raise ValueError(f"RefitRule.alpha must lie in (0, 1), got {self.alpha}")

    def due(self, n_new_since_last: int, pvalue: float) -> bool:
        """Whether to refit now.

        Parameters
        ----------
        n_new_since_last : int
            Readings buffered since the last refit (≥ 0).
        pvalue : float
            :func:`calibration_pvalue` of those readings (ignored below ``every``).
        """
        if n_new_since_last < 0:
            raise ValueError(f"n_new_since_last must be ≥ 0, got {n_new_since_last}")
        if not (0.0 <= pvalue <= 1.0):
            raise ValueError(f"pvalue must lie in [0, 1], got {pvalue}")
        if n_new_since_last >= self.max_every:
            return True
        return n_new_since_last >= self.every and pvalue <= self.alpha


def _readings(X: Array, y: Array) -> tuple[Array, Array]:
    """The readings as float64, shapes checked: X (m, d), y (m,), m ≥ 1, finite."""
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if X.ndim != 2 or len(X) == 0 or y.shape != (len(X),):
        raise ValueError(
            f"readings need X of shape (m, d), m ≥ 1, and y of shape (m,), got {X.shape} "
            f"and {y.shape}"
        )
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
        raise ValueError("readings must be finite (X and y)")
    return X, y


def _squared_distances(X: Array) -> Array:
    """|x_i − x_j|², shape (m, m), from coordinates centred first (UTM northings are
    ~5e6 m: |a|² + |b|² − 2a·b would cancel), differences taken directly (exactly 0 on
    the diagonal)."""
    c = X - X.mean(axis=0)
    diff = c[:, None, :] - c[None, :, :]
    return np.einsum("ijk,ijk->ij", diff, diff)


def _objective(
    theta: Array,
    prior: KernelPrior,
    d2: Array,
    y: Array,
    mean_box: tuple[float, float],
    X: Array,
) -> tuple[float, Array, float]:
    """J(μ̂(θ), θ), its gradient in θ and μ̂ (module docstring); μ̂ is clipped to
    ``mean_box`` (a zero-width box fixes μ)."""
    amp, ls, noise = np.exp(theta)
    m = len(y)
    Kf = np.exp(d2 * (-0.5 / ls**2))
    Kf *= amp
    L, _ = cholesky_with_jitter(Kf, np.full(m, noise), np.full(m, amp), 0, X)
    solved = cho_solve((L, True), np.stack([np.ones(m), y], axis=1))
    k1, ky = solved[:, 0], solved[:, 1]
    tau2 = prior.mean_sd**2
    mean = (ky.sum() + prior.mean / tau2) / (k1.sum() + 1.0 / tau2)  # GLS, shrunk
    mean = float(min(max(mean, mean_box[0]), mean_box[1]))
    alpha = ky - mean * k1  # K⁻¹(y − μ1) (R&W Alg. 2.1, line 3)
    r = y - mean
    s = prior.log_sd
    dev = (theta - np.log([prior.amplitude, prior.length_scale, prior.noise])) / s
    value = (
        0.5 * float(r @ alpha)
        + float(np.log(np.diag(L)).sum())
        + 0.5 * m * _LOG_2PI
        + 0.5 * float(dev @ dev)
        + 3.0 * (math.log(s) + 0.5 * _LOG_2PI)
        + 0.5 * (mean - prior.mean) ** 2 / tau2
        + math.log(prior.mean_sd)
        + 0.5 * _LOG_2PI
    )
    # ∂J/∂θ_j = ½ tr((K⁻¹ − ααᵀ) ∂K/∂θ_j) (R&W eq. 5.9, sign for a minimum), with
    # tr(ααᵀ M) = αᵀMα. dpotri leaves K⁻¹ in the lower triangle and L's zeros above it
    # (in Fortran order: its transpose is the C-ordered upper triangle, as fast to sweep as
    # Kf); every ∂K is symmetric, so tr(K⁻¹ M) = 2 Σ_triangle(K⁻¹ ∘ M) − Σ_i K⁻¹_ii M_ii,
    # with no symmetrised copy of K⁻¹ and no ααᵀ formed.
    inv, info = dpotri(L, lower=1)
    if info != 0:
        raise NumericalError(f"inverting the readings' covariance failed (LAPACK info {info})")
    inv = inv.T
    inv_diag = np.diag(inv).copy()
    dK_ls = Kf * d2  # ∂K/∂log ℓ · ℓ² (its diagonal is 0)
    grad = np.array(
        [
            0.5 * (2.0 * float((inv * Kf).sum()) - amp * inv_diag.sum() - alpha @ Kf @ alpha),
            0.5 * (2.0 * float((inv * dK_ls).sum()) - alpha @ dK_ls @ alpha) / ls**2,
            0.5 * noise * (inv_diag.sum() - alpha @ alpha),
        ]
    )
    grad += dev / s
    return value, grad, mean

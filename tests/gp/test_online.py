import math

import numpy as np
import pytest
from scipy.stats import binom, chi2, multivariate_normal, norm
from threadpoolctl import threadpool_limits

from aslap.gp.fit import SpatialModel
from aslap.gp.kernels import RBF
from aslap.gp.online import (
    KernelPrior,
    RefitRule,
    calibration_pvalue,
    map_refit,
    neg_log_posterior,
)

# The survey's fit, in normalised units: field sd √0.05 ≈ 0.22, ℓ = 40 m, SNR 10.
SURVEY = SpatialModel(RBF(0.05, 40.0), 0.005, 0.0)
# Mission day: mean 0.3 higher, amplitude 2×, length scale 1.5×.
MISSION = SpatialModel(RBF(0.10, 60.0), 0.005, 0.3)
# 400 readings over 3 km × 3 km: 150 m apart on average (2.5 ℓ), so about 400 nearly
# independent looks at the mean (its GLS standard error is ≈ 0.025 here, so 0.1 is a
# 4-sigma tolerance) with enough close pairs to pin ℓ. A denser design (1.2 km square)
# sees fewer independent patches and recovers σ_f² only to a factor ≈ 1.2 (1 sd).
SIDE = 3000.0


def draw_field(model, m, side, rng):
    """m readings of a GP draw from ``model`` at uniform positions in a square (metres)."""
    X = rng.uniform(0.0, side, size=(m, 2))
    K = model.kernel(X, X)
    K[np.diag_indices_from(K)] += model.noise
    return X, model.mean + np.linalg.cholesky(K) @ rng.normal(size=m)


def log_coordinates(model):
    """(μ, log σ_f², log ℓ, log σ_n²) of a model."""
    k = model.kernel
    return np.array(
        [model.mean, math.log(k.amplitude), math.log(k.length_scale), math.log(model.noise)]
    )


def from_log_coordinates(v):
    return SpatialModel(RBF(math.exp(v[1]), math.exp(v[2])), math.exp(v[3]), float(v[0]))


@pytest.fixture(scope="module", autouse=True)
def one_blas_thread():
    """One BLAS thread, as under pytest-xdist: the refits are 3–600-point LAPACK calls,
    which threads only slow down (ten times, on a shared two-core machine)."""
    with threadpool_limits(1):
        yield


@pytest.fixture(scope="module")
def prior():
    return KernelPrior.around(SURVEY)


@pytest.fixture(scope="module")
def mission_readings():
    return draw_field(MISSION, 400, SIDE, np.random.default_rng(20240611))


def test_prior_around_survey():
    """The prior is centred on the survey with mean sd √σ_f², and its box is ×/÷ 20."""
    p = KernelPrior.around(SURVEY)
    assert p.centre == SURVEY
    assert p.mean_sd == pytest.approx(math.sqrt(0.05), rel=1e-15)
    box = p.bounds()
    assert box["amplitude"] == pytest.approx((0.05 / 20, 0.05 * 20), rel=1e-15)
    assert box["length_scale"] == pytest.approx((2.0, 800.0), rel=1e-15)
    assert box["noise"] == pytest.approx((0.005 / 20, 0.1), rel=1e-15)
    assert box["mean"] == pytest.approx((-6 * math.sqrt(0.05), 6 * math.sqrt(0.05)), rel=1e-15)
    # A sensor floor above the survey's noise/20 raises the noise's lower bound; the
    # absolute floor 1e-6 holds for a nearly noise-free survey.
    assert p.bounds(noise_floor=0.002)["noise"] == pytest.approx((0.002, 0.1), rel=1e-15)
    tiny = KernelPrior.around(SpatialModel(RBF(1.0, 10.0), 1e-7, 0.0))
    assert tiny.bounds()["noise"][0] == 1e-6
    with pytest.raises(ValueError, match="isotropic"):
        KernelPrior.around(SpatialModel(RBF(1.0, (10.0, 20.0)), 0.01, 0.0))


def test_objective_matches_dense_densities(prior):
    """J equals −log N(y; μ1, K) − Σ log N(θ_j; c_j, s²) − log N(μ; μ₀, τ²)."""
    X, y = draw_field(MISSION, 30, 500.0, np.random.default_rng(3))
    model = SpatialModel(RBF(0.08, 55.0), 0.004, 0.2)
    K = model.kernel(X, X) + model.noise * np.eye(30)
    centre = log_coordinates(prior.centre)
    expected = (
        -multivariate_normal(np.full(30, model.mean), K).logpdf(y)
        - norm(centre[1:], prior.log_sd).logpdf(log_coordinates(model)[1:]).sum()
        - norm(prior.mean, prior.mean_sd).logpdf(model.mean)
    )
    assert neg_log_posterior(prior, model, X, y) == pytest.approx(expected, rel=1e-11)


def test_map_optimum_has_zero_gradient_and_beats_the_centre(prior, mission_readings):
    """At the MAP the numerical gradient of J in (μ, log σ_f², log ℓ, log σ_n²) vanishes,
    the mean is the shrunk GLS estimate, and J is lower than at the prior's centre."""
    X, y = mission_readings
    fit = map_refit(prior, X, y)
    assert fit.converged and fit.at_bounds == ()
    best = log_coordinates(fit.model)
    assert fit.objective == pytest.approx(neg_log_posterior(prior, fit.model, X, y), rel=1e-12)
    h = 1e-5
    grad = np.array(
        [
            (
                neg_log_posterior(prior, from_log_coordinates(best + h * e), X, y)
                - neg_log_posterior(prior, from_log_coordinates(best - h * e), X, y)
            )
            / (2 * h)
            for e in np.eye(4)
        ]
    )
    centre = prior.centre
    at_centre = neg_log_posterior(prior, centre, X, y)
    # The data move J by thousands of nats from the centre; at the optimum every partial
    # derivative is below 1e-3 nats per unit (of μ or of a log-hyperparameter).
    assert at_centre - fit.objective > 100.0
    np.testing.assert_array_less(np.abs(grad), 1e-3)
    # μ̂ = (1ᵀK⁻¹y + μ₀/τ²) / (1ᵀK⁻¹1 + 1/τ²) by a dense solve at the fitted θ.
    m = fit.model
    K = m.kernel(X, X) + m.noise * np.eye(len(y))
    k1, ky = np.linalg.solve(K, np.ones(len(y))), np.linalg.solve(K, y)
    tau2 = prior.mean_sd**2
    gls = (ky.sum() + prior.mean / tau2) / (k1.sum() + 1 / tau2)
    assert m.mean == pytest.approx(gls, abs=1e-10)


def test_many_readings_recover_the_mission_field(prior, mission_readings):
    """400 readings of a field with mean +0.3, σ_f² × 2 and ℓ × 1.5 recover them."""
    X, y = mission_readings
    fit = map_refit(prior, X, y)
    m = fit.model
    K = MISSION.kernel(X, X) + MISSION.noise * np.eye(len(y))
    se = 1.0 / math.sqrt(np.linalg.solve(K, np.ones(len(y))).sum())
    assert se < 0.03  # the design makes 0.1 a ≥ 3-sigma tolerance
    assert abs(m.mean - MISSION.mean) < 0.1
    assert 1 / 1.4 < m.kernel.amplitude / MISSION.kernel.amplitude < 1.4
    assert 1 / 1.4 < m.kernel.length_scale / MISSION.kernel.length_scale < 1.4
    # ... and away from the prior: the survey's values are outside these intervals.
    assert m.kernel.amplitude / SURVEY.kernel.amplitude > 1.4
    assert m.kernel.length_scale / SURVEY.kernel.length_scale > 1.2


def test_few_readings_stay_near_the_prior(prior):
    """5 readings of the mission field (σ_f² really 2×, ℓ 1.5×) leave the refit within
    ×/÷ 1.5 of the prior's centre. Amplitude is what 5 readings inform most (about 9 % of
    draws move it further), so 50 seeded draws are scored: ≥ 78 % within ×/÷ 1.5 for σ_f²
    (about 91 % expected), ≥ 88 % for ℓ and σ_n² (about 96 % and 100 %), and the median
    draw within ×/÷ 1.3 for all three (about 1.2, 1.13 and 1.03 expected)."""
    rng = np.random.default_rng(11)
    ratios = []
    for _ in range(50):
        X, y = draw_field(MISSION, 5, 200.0, rng)
        m = map_refit(prior, X, y).model
        ratios.append(
            [
                m.kernel.amplitude / prior.amplitude,
                m.kernel.length_scale / prior.length_scale,
                m.noise / prior.noise,
            ]
        )
    off = np.abs(np.log(ratios))
    within = (off < math.log(1.5)).mean(axis=0)
    assert within[0] >= 0.78
    assert within[1] >= 0.88 and within[2] >= 0.88
    np.testing.assert_array_less(np.median(off, axis=0), math.log(1.3))


def test_a_wildly_different_field_stops_at_the_bounds(prior):
    """Mean +50 and σ_f² × 400: the MAP sits on the box's faces (mean, amplitude), not
    beyond, and every hyperparameter stays inside its box."""
    wild = SpatialModel(RBF(20.0, 40.0), 0.005, 50.0)
    X, y = draw_field(wild, 200, SIDE, np.random.default_rng(5))
    fit = map_refit(prior, X, y)
    box = prior.bounds()
    m = fit.model
    values = {
        "mean": m.mean,
        "amplitude": m.kernel.amplitude,
        "length_scale": m.kernel.length_scale,
        "noise": m.noise,
    }
    assert {"mean", "amplitude"} <= set(fit.at_bounds)
    assert m.mean == box["mean"][1]
    assert m.kernel.amplitude == box["amplitude"][1]
    for name, v in values.items():
        lo, hi = box[name]
        assert lo <= v <= hi, name
        assert (name in fit.at_bounds) == (v in (lo, hi)), name


def test_noise_never_drops_below_the_sensor_floor(prior):
    """Nearly noise-free readings (σ_n² = 1e-8) pull the noise down: it stops at the
    sensor floor given (1e-3, above the survey's 0.005/20), and at the box's 2.5e-4
    without one."""
    clean = SpatialModel(RBF(0.05, 40.0), 1e-8, 0.0)
    X, y = draw_field(clean, 200, 200.0, np.random.default_rng(6))
    floored = map_refit(prior, X, y, noise_floor=1e-3)
    assert floored.model.noise == 1e-3
    assert "noise" in floored.at_bounds
    free = map_refit(prior, X, y)
    assert free.model.noise == prior.bounds()["noise"][0] == pytest.approx(2.5e-4, rel=1e-12)
    assert free.at_bounds == ("noise",)


def test_refit_of_300_readings_converges(prior):
    """m = 300 (a mission's worth of one field's readings) converges inside the box (its
    time is benchmarks/bench_mission_day.py's, not a test's)."""
    X, y = draw_field(MISSION, 300, SIDE, np.random.default_rng(8))
    with threadpool_limits(1):
        fit = map_refit(prior, X, y)
    assert fit.converged
    assert fit.at_bounds == ()


def test_calibration_pvalue_closed_form():
    """Two residuals of 2 sd each: S = 8, z̄ = 2, so p = 2 min(2e⁻⁴, 2Φ(−2√2)) = 4Φ(−2√2)."""
    p = calibration_pvalue(np.array([4.0, 4.0]), np.array([4.0, 4.0]))
    assert 2 * math.exp(-4) == pytest.approx(2 * chi2.sf(8.0, 2), rel=1e-12)
    assert p == pytest.approx(4 * norm.cdf(-2 * math.sqrt(2)), rel=1e-12)
    # No evidence at all: S = k exactly near the median, z̄ = 0 → p capped at 1.
    assert calibration_pvalue(np.array([1.0, -1.0]), np.ones(2)) == 1.0
    with pytest.raises(ValueError, match=r"shape \(k,\)"):
        calibration_pvalue(np.ones(3), np.ones(4))


def rejection_rate(rng, draws, k, scale=1.0, shift=0.0, alpha=0.01):
    """Share of ``draws`` batches of k residuals r = √v (shift + scale·N(0,1)) rejected."""
    v = rng.uniform(0.1, 2.0, size=(draws, k))  # heteroscedastic predictive variances
    r = np.sqrt(v) * (shift + scale * rng.normal(size=(draws, k)))
    return np.mean([calibration_pvalue(r[i], v[i]) <= alpha for i in range(draws)])


def test_calibrated_residuals_are_rejected_at_the_nominal_rate():
    """2,000 calibrated batches of k = 20: the 1 % test rejects 1 % of them (Bonferroni:
    at most 1 %; the two tests' overlap is small), within Binomial(2000, 0.01) bounds."""
    rate = rejection_rate(np.random.default_rng(1), 2000, 20)
    lo, hi = binom.ppf(1e-4, 2000, 0.01), binom.isf(1e-4, 2000, 0.01)
    assert lo <= rate * 2000 <= hi


def test_overdispersed_residuals_are_rejected():
    """Residuals with 3× the variance. No level-1 % test reaches 95 % power at k = 20
    (the most powerful, one-sided χ²₂₀, has 0.897); the spread test alone, at 0.5 %, has
    P(3χ²₂₀ > χ²₂₀(0.9975)) = 0.825, a lower bound for the combined test. From k = 35
    on that bound exceeds 0.97."""
    rng = np.random.default_rng(2)
    power20 = chi2.sf(chi2.isf(0.0025, 20) / 3, 20)
    assert power20 == pytest.approx(0.8248, abs=1e-4)
    rate20 = rejection_rate(rng, 2000, 20, scale=math.sqrt(3))
    slack = 4 * math.sqrt(power20 * (1 - power20) / 2000)
    assert power20 - slack <= rate20 <= 0.90
    assert rejection_rate(rng, 2000, 35, scale=math.sqrt(3)) >= 0.95


def test_mean_shift_of_one_sd_is_rejected():
    """Every residual 1 sd off. The mean test alone, at 0.5 %, rejects with probability
    1 − Φ(Φ⁻¹(0.9975) − √k): 0.952 at k = 20 (so "≥ 95 %" holds only just, in
    expectation) and 0.993 at k = 30; the combined test does at least as well, up to
    binomial noise over 2,000 batches."""
    rng = np.random.default_rng(3)
    for k in (20, 30):
        power = norm.sf(norm.isf(0.0025) - math.sqrt(k))
        slack = 4 * math.sqrt(power * (1 - power) / 2000)
        assert rejection_rate(rng, 2000, k, shift=1.0) >= power - slack
    assert norm.sf(norm.isf(0.0025) - math.sqrt(20)) == pytest.approx(0.952, abs=1e-3)


@pytest.mark.parametrize(
    ("n", "pvalue", "due"),
    [
        (0, 0.0, False),  # nothing buffered
        (19, 0.0, False),  # rejected, but too few readings to act on
        (20, 0.0, True),
        (20, 0.01, True),  # p ≤ α rejects
        (20, 0.0101, False),
        (57, 0.5, False),  # calibrated
        (99, 0.9, False),
        (100, 1.0, True),  # max_every reached: refit regardless
        (250, 0.9, True),
    ],
)
def test_refit_rule_truth_table(n, pvalue, due):
    """RefitRule(every=20, alpha=0.01, max_every=100).due over the cases of its rule."""
    assert RefitRule().due(n, pvalue) is due


def test_refit_rule_rejects_nonsense():
    """Invalid rules and inputs raise ValueError naming what would be valid."""
    with pytest.raises(ValueError, match="every ≤ max_every"):
        RefitRule(every=50, max_every=20)
    with pytest.raises(ValueError, match=r"alpha must lie in \(0, 1\)"):
        RefitRule(alpha=0.0)
    with pytest.raises(ValueError, match=r"pvalue must lie in \[0, 1\]"):
        RefitRule().due(30, float("nan"))

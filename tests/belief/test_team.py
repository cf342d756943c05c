"""The team's belief inside missions: pseudo-readings as h_s says, refine with each
co-located pair once, and calibration metrics on closed-form cases."""

import numpy as np
import pytest

from aslap.belief import Team, TeamBelief
from aslap.config import MissionConfig
from aslap.sim.mission import run_mission
from aslap.world.metrics import calibration


@pytest.mark.parametrize("errors", ["place", "visit"])
def test_pseudo_readings_in_a_mission_carry_h_s_value_and_noise(synthetic_world, errors):
    """Without refine h_s stays the offline model, so every pseudo-reading of a mission
    can be recomputed from the robots' own readings: value m_h(z); noise (1 − ρ)·v_h(z)
    under place errors (the rest is the shared place term), v_h(z) under visit errors."""
    w = synthetic_world
    T = 8
    cfg = MissionConfig(horizon=T, refine=False, pseudo_errors=errors, planner="paper")
    res = run_mission(w, cfg, np.array([5, 60]), np.random.default_rng(1))
    for t in range(2):  # field t, pseudo-readings from robot s = 1 − t (sensor s)
        s = 1 - t
        X, y, noise = res.observations[t]
        # Per step: the pseudo-reading first, then the field's own reading (step 0: own).
        pseudo_y, pseudo_noise = y[1::2], noise[1::2]
        assert len(pseudo_y) == T
        mean, var = w.correlations[s].predict(res.readings[1:, s])
        rho = w.residuals[(s, t)].place_fraction if errors == "place" else 0.0
        np.testing.assert_allclose(pseudo_y, mean[:, 0], rtol=1e-12)
        np.testing.assert_allclose(pseudo_noise, (1 - rho) * var[:, 0], rtol=1e-12)
        np.testing.assert_allclose(X[1::2], w.grid.centres[res.paths[1:, s]])
        np.testing.assert_allclose(noise[0::2], w.spatial[t].noise)


def belief(world, **kw):
    cfg = MissionConfig(horizon=10, **kw)
    return TeamBelief(world, Team.of(world, 1), cfg, 1)


def test_refine_uses_each_co_located_pair_once(synthetic_world):
    """Robot 1 reads cell 7 once; robot 0 then reads it three times: one pair, not
    three (a revisit does not re-pair the same stale reading). A second reading of
    robot 1 there pairs with one of robot 0's waiting readings."""
    w = synthetic_world
    b = belief(w)
    counts = lambda: (b.h[0][0].count_.sum(), b.h[0][1].count_.sum())  # noqa: E731
    base = counts()
    b.observe(np.array([0, 1]), np.array([[3, 9]]), np.array([[0.4, 0.5]]), first=True)
    b.observe(np.array([1]), np.array([[7]]), np.array([[0.55]]))
    for z in (0.41, 0.42, 0.43):
        b.observe(np.array([0]), np.array([[7]]), np.array([[z]]))
    assert np.subtract(counts(), base).tolist() == [1, 1]
    b.observe(np.array([1]), np.array([[7]]), np.array([[0.56]]))
    assert np.subtract(counts(), base).tolist() == [2, 2]
    # Both sensors in one cell at one step pair with each other.
    b.observe(np.array([0, 1]), np.array([[20, 20]]), np.array([[0.3, 0.6]]))
    assert np.subtract(counts(), base).tolist() == [3, 3]


def test_refine_runs_inside_a_mission(synthetic_world):
    """Two robots from one cell (the paper's planner, one belief): every step at which
    they stand in one cell is a co-located pair, so h_s ends refined by exactly that many
    pairs. Ties are drawn per robot, so by the planning stream they part at the first
    move or move in lock-step: both kinds are checked."""
    from aslap.sim.mission import run_missions

    w = synthetic_world
    T = 7
    start = np.full((1, 2), w.grid.center_cell())
    cfg = MissionConfig(horizon=T, planner="paper")
    seen = set()
    for seed in range(40):
        res = run_missions(
            w, cfg, start, [np.random.default_rng(0)], [np.random.default_rng(seed)]
        )[0]
        together = int((res.paths[1:, 0] == res.paths[1:, 1]).sum())
        if together in seen:
            continue
        seen.add(together)
        # The experiment-facing result does not expose h; rebuild what refine saw.
        b = belief(w, planner="paper")
        b.observe(np.arange(2), res.paths[:1], res.readings[:1], first=True)
        for t in range(1, T + 1):
            b.observe(np.arange(2), res.paths[t : t + 1], res.readings[t : t + 1])
        for s in range(2):
            assert b.h[0][s].count_.sum() - w.correlations[s].count_.sum() == together
    assert {0, T} <= seen  # missions that parted at once and missions in lock-step


def test_calibration_metrics_closed_form():
    truth = np.zeros(3)
    cov, z2 = calibration(truth, np.array([[0.0, 1.0, 3.0]]), np.ones((1, 3)))
    assert cov[0] == pytest.approx(2 / 3) and z2[0] == pytest.approx(10 / 3)
    # A calibrated Gaussian belief: 95 % coverage and mean z² of 1, up to sampling error.
    rng = np.random.default_rng(0)
    n = 200_000
    sd = rng.uniform(0.1, 2.0, n)
    mean = rng.normal(0.0, sd)
    cov, z2 = calibration(np.zeros(n), mean[None], (sd**2)[None])
    assert abs(cov[0] - 0.95) < 4 * np.sqrt(0.95 * 0.05 / n)
    assert abs(z2[0] - 1.0) < 4 * np.sqrt(2 / n)
    with pytest.raises(ValueError, match="shape"):
        calibration(np.zeros(3), np.zeros((1, 2)), np.ones((1, 2)))


def test_what_if_propagation_leaves_the_belief_alone(synthetic_world):
    """latent_given at Ẑ's own marginals is φ̂ itself; at changed marginals it is φ̂ of
    a belief with those marginals (the tables at those inputs), and the live belief is
    untouched."""
    w = synthetic_world
    b = belief(w)
    b.observe(np.array([0, 1]), np.array([[3, 9]]), np.array([[0.4, 0.5]]), first=True)
    cells = np.array([[0, 3, 9, 50]])
    mean, sd = b.marginals(cells)
    before = b.latent().at(cells)
    same = b.latent_given(cells, mean, sd)
    np.testing.assert_allclose(same.mean, before.mean, rtol=1e-12)
    np.testing.assert_allclose(same.var, before.var, rtol=1e-12)
    known = b.latent_given(cells, mean, np.zeros_like(sd))  # as if Ẑ were known there
    exact = w.latent_map.latent_moments(mean[0], np.zeros_like(sd[0]))
    np.testing.assert_allclose(known.epistemic[0], exact.epistemic, atol=1e-12)
    assert (known.epistemic <= before.epistemic + 1e-12).all()
    np.testing.assert_array_equal(b.latent().at(cells).var, before.var)

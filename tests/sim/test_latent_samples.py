"""Direct latent samples in missions, g's error δ in the belief, and online kernels:
the dwell, the count, δ's posterior against a dense solve, the rebuilt belief against a
fresh one, and the rules' placement."""

import dataclasses

import numpy as np
import pytest

from aslap.belief import Team, TeamBelief
from aslap.config import MissionConfig
from aslap.errors import InputError
from aslap.sim.latent_samples import due_steps, spread_cells
from aslap.sim.mission import run_mission, run_missions


def test_due_steps_closed_form():
    assert due_steps(3, 10, 2).tolist() == [3, 6, 9]
    assert due_steps(1, 150, 2).tolist() == [149]
    assert due_steps(4, 9, 1).tolist() == [3, 5, 7, 9]


def test_spread_cells_are_a_greedy_farthest_point_design():
    rng = np.random.default_rng(4)
    pts = rng.uniform(0, 100, size=(60, 2))
    cells = spread_cells(pts, 6)
    assert len(set(cells.tolist())) == 6
    mid = pts.mean(axis=0)
    assert cells[0] == np.argmin(((pts - mid) ** 2).sum(axis=1))
    for j in range(1, 6):  # each the farthest from those before it, by brute force
        d = np.min(np.linalg.norm(pts[:, None] - pts[cells[:j]][None], axis=2), axis=1)
        assert d[cells[j]] == pytest.approx(d.max(), rel=1e-12)


@pytest.mark.parametrize("rule", ["plan", "random", "spread"])
def test_a_mission_takes_k_samples_and_each_holds_its_robot(synthetic_world, rule):
    w = synthetic_world
    T, K, D = 24, 4, 3
    cfg = MissionConfig(horizon=T, latent_samples=K, latent_dwell=D, latent_rule=rule)
    res = run_mission(w, cfg, np.array([5, 60]), np.random.default_rng(3))
    assert len(res.latent_samples) == K
    held = 0
    for step, robot, cell in res.latent_samples:
        assert step + D - 1 <= T  # its reading arrives within the horizon
        stay = res.paths[step : step + D, robot]
        assert (stay == cell).all(), "the robot stays in its cell for the dwell"
        held += D
    # No observable reading while held: each field's own readings are one per robot-step.
    own = sum(int(np.isfinite(res.observations[t][2]).sum()) for t in range(2))
    # With h_s (the default) every reading after step 0 also makes a pseudo-reading of
    # the other field: the fields hold both.
    steps_read = 2 * (T + 1) - held
    assert own == steps_read + (steps_read - 2)


def test_the_latent_reading_corrects_phi_by_the_closed_form(synthetic_world):
    """δ = s·u with u stationary: its posterior from the readings against a dense solve
    with δ's own kernel s(x) s(x') σ_u² ρ(x − x'), the g-part's mean as the residuals'
    base and its variance outside δ in their noise."""
    w = synthetic_world
    cfg = MissionConfig(horizon=4, latent_samples=2, planner="paper")
    team = Team.of(w, 1)
    b = TeamBelief(w, team, cfg, 1)
    cells = np.array([[5, 60]])
    b.observe(np.arange(2), cells, w.truth[cells[0], [0, 1]][None], first=True)
    g = b.latent().everywhere()
    y = np.array([0.3, 0.7])
    at = np.array([10, 120])
    b.observe_latent(np.array([0, 0]), at, y)
    d = b.discrepancy
    v, ls = d.hyper[0]
    # The split of the g-part's variance, by hand.
    E, A = g.epistemic[0], g.var[0] - g.epistemic[0]
    white = np.minimum(A, w.latent_map.noise)
    base = E + np.maximum(white - max(w.latent_map.noise - d.prior.white, 0.0), 0.0)
    s = np.sqrt(1.0 + (A - white) / d.prior.variance)
    C = w.grid.centres

    def k(a, c):
        rho = np.exp(-((C[a][:, None] - C[c][None]) ** 2).sum(-1) / (2 * ls**2))
        return v * s[a][:, None] * s[c][None] * rho

    every = np.arange(len(C))
    A_ = k(at, at) + np.diag(w.latent_spatial.noise + base[at])
    r = y - g.mean[0, at]
    mean = k(every, at) @ np.linalg.solve(A_, r)
    var = v * s**2 - np.einsum("ij,ji->i", k(every, at), np.linalg.solve(A_, k(at, every)))
    m = b.mapped()
    np.testing.assert_allclose(m.mean[0], g.mean[0] + mean, atol=1e-10)
    np.testing.assert_allclose(m.var[0], base + var, rtol=1e-9, atol=1e-12)
    # Without a reading φ̂ is as wide as the survey's held-out residual: V − o + σ_δ².
    fresh = TeamBelief(w, team, cfg, 1)
    fresh.observe(np.arange(2), cells, w.truth[cells[0], [0, 1]][None], first=True)
    o = max(w.latent_map.noise - d.prior.white, 0.0)
    gv = fresh.latent().everywhere().var[0]
    np.testing.assert_allclose(fresh.mapped().var[0], gv - o + d.prior.variance, rtol=1e-9)
    # One more reading's value: the fall of Σ Var δ, against conditioning on it.
    c = 77
    A2 = k(np.r_[at, c], np.r_[at, c]) + np.diag(w.latent_spatial.noise + base[np.r_[at, c]])
    K2 = k(every, np.r_[at, c])
    var2 = v * s**2 - np.einsum("ij,ji->i", K2, np.linalg.solve(A2, K2.T))
    np.testing.assert_allclose(d.value(0, np.array([c]), g), (var - var2).sum(), rtol=1e-8)
    # The reading pulls φ̂ towards itself where it was taken.
    assert abs(m.mean[0, at[0]] - y[0]) < abs(g.mean[0, at[0]] - y[0])


def test_batched_missions_with_samples_match_missions_alone(synthetic_world):
    w = synthetic_world
    cfg = MissionConfig(horizon=12, latent_samples=3)
    starts = np.array([[5, 60], [100, 7]])
    rngs = lambda: [np.random.default_rng(k) for k in (1, 2)]  # noqa: E731
    both = run_missions(w, cfg, starts, rngs())
    for b in range(2):
        alone = run_mission(w, cfg, starts[b], rngs()[b])
        assert alone.latent_samples == both[b].latent_samples
        np.testing.assert_array_equal(alone.mse, both[b].mse)


def test_latent_samples_leave_the_observable_noise_alone(synthetic_world):
    """The samples draw from their own stream: every reading's noise (reading − truth at
    its cell), at every step, is the mission's without samples, though the paths
    differ."""
    w = synthetic_world
    T = 12
    plain = run_mission(w, MissionConfig(horizon=T), np.array([5, 60]), np.random.default_rng(9))
    cfg = MissionConfig(horizon=T, latent_samples=3, latent_rule="spread")
    res = run_mission(w, cfg, np.array([5, 60]), np.random.default_rng(9))
    assert len(res.latent_samples) == 3
    assert (res.paths != plain.paths).any()

    def noise(r):
        return r.readings - w.truth[r.paths, r.sensors[None, :]]

    np.testing.assert_allclose(noise(res), noise(plain), rtol=0, atol=1e-15)


def test_bad_latent_settings_are_refused():
    with pytest.raises(InputError, match="--latent-samples"):
        MissionConfig(horizon=10, latent_samples=-1)
    with pytest.raises(InputError, match="--latent-samples"):
        MissionConfig(horizon=10, latent_samples=11)
    with pytest.raises(InputError, match="latent-sample rule"):
        MissionConfig(latent_samples=2, latent_rule="nearest")
    with pytest.raises(InputError, match="needs --discrepancy survey"):
        MissionConfig(latent_samples=2, discrepancy="off")
    with pytest.raises(InputError, match="budget"):
        MissionConfig(latent_samples=2, budget=500.0)
    assert MissionConfig().discrepancy == "off"
    assert MissionConfig(latent_samples=1).discrepancy == "survey"


def test_a_rebuilt_belief_is_the_fresh_belief_of_the_new_models(synthetic_world):
    """Online kernels: the belief rebuilt under refitted models equals a belief built on
    those models that took the same readings (h_s frozen: refine off, so its
    pseudo-readings are the same)."""
    w = synthetic_world
    cfg = MissionConfig(horizon=6, online_kernels="map", refine=False)
    team = Team.of(w, 1)
    rng = np.random.default_rng(5)
    steps = [rng.integers(0, w.grid.n_cells, size=(1, 2)).astype(np.int64) for _ in range(5)]
    values = [rng.normal(0.5, 0.1, size=(1, 2)) for _ in range(5)]
    old = TeamBelief(w, team, cfg, 1)
    for t, (c, z) in enumerate(zip(steps, values, strict=True)):
        old.observe(np.arange(2), c, z, first=t == 0)
    new_models = tuple(
        dataclasses.replace(m, mean=m.mean + 0.1, noise=2 * m.noise) for m in w.spatial
    )
    w2 = w.with_spatial(new_models)
    rebuilt = old.rebuilt(w2)
    fresh = TeamBelief(w2, Team.of(w2, 1), cfg, 1)
    for t, (c, z) in enumerate(zip(steps, values, strict=True)):
        fresh.observe(np.arange(2), c, z, first=t == 0)
    for a, f in zip(rebuilt.fields, fresh.fields, strict=True):
        np.testing.assert_allclose(a.mean, f.mean, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(a.var, f.var, rtol=1e-12, atol=1e-14)
    assert not np.allclose(old.fields[0].mean, rebuilt.fields[0].mean)


def test_online_kernels_refit_logs_in_a_mission(synthetic_world):
    """A mission whose readings disagree with the survey's mean refits its fields (the
    calibration test or the buffer), and every refit is logged with its cost."""
    w = synthetic_world
    shifted = dataclasses.replace(w, truth=w.truth + 0.3)
    cfg = MissionConfig(horizon=40, online_kernels="map", planner="paper")
    res = run_mission(shifted, cfg, np.array([5, 60]), np.random.default_rng(2))
    assert np.isfinite(res.mse).all()
    assert res.refits, "readings 0.3 above the survey's mean must fail the calibration test"
    first = res.refits[0]
    assert first["after"]["mean"] > first["before"]["mean"] + 0.1
    assert first["seconds"] > 0 and first["pvalue"] <= 0.01 or first["buffered"] >= 100
    with pytest.raises(ValueError, match="batch must be 1"):
        TeamBelief(w, Team.of(w, 1), cfg, 2)

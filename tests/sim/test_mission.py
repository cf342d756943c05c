import numpy as np
import pytest
from scipy import stats

from aslap.belief import FormRule, field_posterior
from aslap.config import MissionConfig
from aslap.models.propagation import monte_carlo
from aslap.sim.mission import run_mission, run_missions, team_sensors
from aslap.world.grid import OFFSETS


def starts_for(world, N, seed=0):
    return np.random.default_rng(seed).integers(0, world.grid.n_cells, N)


def test_seeded_mission_is_reproducible(synthetic_world):
    cfg = MissionConfig(horizon=20)
    st = starts_for(synthetic_world, 2)
    a = run_mission(synthetic_world, cfg, st, np.random.default_rng(5))
    b = run_mission(synthetic_world, cfg, st, np.random.default_rng(5))
    np.testing.assert_array_equal(a.paths, b.paths)
    np.testing.assert_array_equal(a.mse, b.mse)
    c = run_mission(synthetic_world, cfg, st, np.random.default_rng(6))
    assert not np.array_equal(a.readings, c.readings)


def test_paths_move_to_water_neighbours(synthetic_world):
    cfg = MissionConfig(horizon=30, robots_per_sensor=2)
    res = run_mission(
        synthetic_world, cfg, starts_for(synthetic_world, 4), np.random.default_rng(0)
    )
    g = synthetic_world.grid
    assert res.paths.shape == (31, 4)
    for t in range(1, 31):
        for r in range(4):
            assert res.paths[t, r] in g.neighbours[res.paths[t - 1, r]]


def dense_field(model, X, cells, y):
    """R&W eq. 2.22–2.24 by a direct solve: posterior mean and variance at every cell."""
    K = model.kernel(X[cells], X[cells]) + model.noise * np.eye(len(cells))
    Ks = model.kernel(X[cells], X)
    mean = model.mean + Ks.T @ np.linalg.solve(K, y - model.mean)
    var = model.kernel.amplitude - np.einsum("ij,ij->j", Ks, np.linalg.solve(K, Ks))
    return mean, np.maximum(var, 0.0)


def test_final_belief_equals_dense_solve_of_all_readings(synthetic_world):
    """No refit on the hot path, yet the mission's final φ̂ is g pushed through the exact
    GP posterior of every reading (a direct dense solve), and agrees with Monte Carlo."""
    w = synthetic_world
    cfg = MissionConfig(horizon=25, correlation=False)
    res = run_mission(w, cfg, starts_for(w, 2, 3), np.random.default_rng(1))
    X = w.grid.centres
    means, variances = [], []
    for s, model in enumerate(w.spatial):
        cells = res.paths[:, res.sensors == s].ravel()
        y = res.readings[:, res.sensors == s].ravel()
        m, v = dense_field(model, X, cells, y)
        means.append(m)
        variances.append(v)
    mean, var = np.stack(means, 1), np.stack(variances, 1)
    np.testing.assert_allclose(res.field_variance, var.T, atol=1e-9)
    direct = w.latent_map.moments(mean, var)
    np.testing.assert_allclose(res.latent.mean, direct.mean, atol=1e-9)
    np.testing.assert_allclose(res.latent.var, direct.var, atol=1e-9)
    # φ̂ is g pushed through that belief: against a large Monte Carlo sample through g.
    K = 20000
    mc = monte_carlo(mean, var, w.latent_map.predict_fast, K, np.random.default_rng(9))
    se = np.sqrt(mc.epistemic / K)
    assert (np.abs(res.latent.mean - mc.mean) <= 5 * se + 1e-3).all()
    np.testing.assert_allclose(res.latent.var, mc.var, rtol=0.05)
    assert res.mse[-1] == pytest.approx(np.mean((mc.mean - w.latent_truth) ** 2), rel=0.02)


def test_correlation_adds_pseudo_observations(synthetic_world):
    """Condition correlation: each reading of sensor s conditions every other field too,
    at the reading robot's cell, with h_s's mean and variance."""
    T, k = 10, 2
    w = synthetic_world
    res = run_mission(
        w, MissionConfig(horizon=T, robots_per_sensor=k), starts_for(w, 4), np.random.default_rng(0)
    )
    # Real: k robots × (T+1) steps; pseudo: the other sensor's k robots × T steps.
    for s in range(2):
        X, y, noise = res.observations[s]
        assert len(y) == k * (T + 1) + k * T
        cells = {tuple(c) for c in np.round(X, 6)}
        visited = {tuple(c) for c in np.round(w.grid.centres[res.paths.reshape(-1)], 6)}
        assert cells <= visited
        # Pseudo-observations carry h_s's predicted variance, not the sensor's noise.
        assert (~np.isclose(noise, w.spatial[s].noise)).sum() == k * T
    res = run_mission(
        w,
        MissionConfig(horizon=T, robots_per_sensor=k, correlation=False),
        starts_for(w, 4),
        np.random.default_rng(0),
    )
    for s in range(2):
        X, y, noise = res.observations[s]
        assert len(y) == k * (T + 1)
        np.testing.assert_allclose(noise, w.spatial[s].noise)


def test_mission_never_refits_a_gp(synthetic_world, monkeypatch):
    from sklearn.gaussian_process import GaussianProcessRegressor

    def boom(*a, **k):
        raise AssertionError("a GP was fitted from scratch during a mission")

    monkeypatch.setattr(GaussianProcessRegressor, "fit", boom)
    run_mission(
        synthetic_world,
        MissionConfig(horizon=15),
        starts_for(synthetic_world, 2),
        np.random.default_rng(0),
    )


def test_team_sensors_and_start_validation(synthetic_world):
    np.testing.assert_array_equal(team_sensors(3, 2), [0, 0, 1, 1, 2, 2])
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        run_mission(
            synthetic_world, MissionConfig(horizon=2), np.array([0, 1, 2]), np.random.default_rng(0)
        )
    with pytest.raises(ValueError, match="water-cell indices"):
        run_mission(
            synthetic_world,
            MissionConfig(horizon=2),
            np.array([0, 10**6]),
            np.random.default_rng(0),
        )


def test_team_update_lockstep_versus_sequential(synthetic_world):
    """The paper's planner from one shared start cell. Robots that choose from the same
    belief see the same scores: where the best is unique they move together, and where
    neighbours tie (the four diagonals, after one reading at the cell) each draws its own
    (ties are ties), so about three pairs in four part at the first move. Choosing one
    after another, the second robot sees the first's reading, and the team spreads out."""
    w = synthetic_world
    start = np.full(2, w.grid.center_cell())
    B = 200
    first = run_missions(
        w,
        MissionConfig(horizon=1, planner="paper"),
        np.tile(start, (B, 1)),
        [np.random.default_rng([0, b]) for b in range(B)],
    )
    moves = np.array([r.paths[1] for r in first])  # (B, 2)
    diagonals = [w.grid.neighbours[start[0]][k] for k, (a, c) in enumerate(OFFSETS) if a and c]
    assert np.isin(moves, diagonals).all()
    parted = int((moves[:, 0] != moves[:, 1]).sum())
    lo, hi = stats.binom.ppf([1e-4, 1 - 1e-4], B, 0.75)
    assert lo <= parted <= hi
    seq = MissionConfig(horizon=20, team_update="sequential", planner="paper")
    apart = run_mission(w, seq, start, np.random.default_rng(0))
    assert (apart.paths[:, 0] != apart.paths[:, 1]).sum() > 10
    g = w.grid
    for t in range(1, 21):
        for r in range(2):
            assert apart.paths[t, r] in g.neighbours[apart.paths[t - 1, r]]


@pytest.mark.parametrize(
    "config",
    [
        MissionConfig(horizon=15),
        MissionConfig(horizon=15, correlation=False),
        MissionConfig(horizon=15, team_update="sequential", robots_per_sensor=2),
        MissionConfig(horizon=8, propagation="monte-carlo", mc_samples=16),
        MissionConfig(horizon=10, planner="info-gain", robots_per_sensor=2),
        MissionConfig(horizon=10, planner="info-gain", correlation=False),
        MissionConfig(horizon=8, planner="lookahead", robots_per_sensor=2),
        MissionConfig(horizon=8, planner="info-gain", propagation="monte-carlo", mc_samples=16),
    ],
    ids=[
        "correlation",
        "independent",
        "sequential",
        "monte-carlo",
        "info-gain",
        "info-gain-independent",
        "lookahead",
        "info-gain-monte-carlo",
    ],
)
def test_batched_missions_equal_missions_run_alone(synthetic_world, config):
    """run_missions: every mission of a batch is the mission run alone (same moves, same
    MSE curve), whichever missions it is batched with."""
    from aslap.sim.mission import run_missions, team_sensors

    w = synthetic_world
    N = len(team_sensors(w.n_sensors, config.robots_per_sensor))
    starts = np.random.default_rng(3).integers(0, w.grid.n_cells, size=(4, N))
    alone = [run_mission(w, config, starts[b], np.random.default_rng(b)) for b in range(4)]
    batch = run_missions(w, config, starts, [np.random.default_rng(b) for b in range(4)])
    other = run_missions(w, config, starts[2:], [np.random.default_rng(b) for b in (2, 3)])
    for b in range(4):
        np.testing.assert_array_equal(batch[b].paths, alone[b].paths)
        np.testing.assert_allclose(batch[b].mse, alone[b].mse, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(batch[b].z2, alone[b].z2, rtol=1e-12, atol=1e-15)
    for b in (2, 3):
        np.testing.assert_array_equal(other[b - 2].paths, alone[b].paths)
        np.testing.assert_allclose(other[b - 2].mse, alone[b].mse, rtol=1e-12, atol=1e-15)


def test_covariance_form_gives_the_same_missions(synthetic_world):
    """Past m > 2n readings per field the engine keeps Σ (n × n) instead of V (m × n):
    forced on here, the missions are the same."""
    w = synthetic_world
    cfg = MissionConfig(horizon=12, robots_per_sensor=2, planner="paper")
    starts = starts_for(w, 4)
    ref = run_mission(w, cfg, starts, np.random.default_rng(5))
    rule = FormRule(covariance_ratio=0.0)
    assert type(field_posterior(w, 0, 1, 10, rule)).__name__ == "BatchCovarianceGP"
    cov = run_mission(w, cfg, starts, np.random.default_rng(5), rule=rule)
    np.testing.assert_array_equal(cov.paths, ref.paths)
    np.testing.assert_allclose(cov.mse, ref.mse, rtol=1e-9, atol=1e-12)


def test_sparse_form_on_a_fine_grid_gives_nearly_the_same_mission():
    """Forced on a small grid, the inducing-cell form reproduces the exact mission's MSE
    curve closely (paths may part where two candidates' scores nearly tie)."""
    from aslap.config import ScenarioConfig
    from aslap.world.scenario import build_world

    w = build_world(ScenarioConfig(grid=(40, 40)))
    cfg = MissionConfig(horizon=25, robots_per_sensor=4)
    starts = starts_for(w, 8)
    exact = run_mission(w, cfg, starts, np.random.default_rng(2))
    rule = FormRule(sparse_from_cells=0)
    assert type(field_posterior(w, 0, 1, 10_000, rule)).__name__ == "BatchSparseGP"
    sparse = run_mission(w, cfg, starts, np.random.default_rng(2), rule=rule)
    np.testing.assert_allclose(sparse.mse, exact.mse, rtol=0.02)


def test_a_non_finite_reading_fails_fast_naming_step_and_trial(
    synthetic_world, tmp_path, monkeypatch
):
    """A sensor that returns NaN mid-mission: the mission stops at that step with a
    NumericalError naming it, and a sweep records the failing trial and step."""
    import dataclasses

    from aslap.errors import NumericalError
    from aslap.sweep import make_setting, run_sweep

    w = synthetic_world
    starts = starts_for(w, 2)
    truth = w.truth.copy()
    mask = np.ones(w.grid.n_cells, dtype=bool)
    mask[starts] = False
    truth[mask] = np.nan  # every cell but the start cells reads NaN
    broken = dataclasses.replace(w, truth=truth)
    with pytest.raises(NumericalError, match=r"^step 1: observations must be finite"):
        run_mission(broken, MissionConfig(horizon=5), starts, np.random.default_rng(0))
    import json

    from aslap.config import ExperimentConfig, ScenarioConfig, to_dict
    from aslap.world.scenario import World

    monkeypatch.setattr(World, "oracle_floor", lambda self: 0.0)  # truth is NaN here
    cfg = ExperimentConfig(scenario=ScenarioConfig(), mission=MissionConfig(horizon=4), trials=2)
    sid = json.dumps(to_dict(cfg.scenario), sort_keys=True)
    res = run_sweep([make_setting(cfg)], tmp_path / "o", workers=1, worlds={sid: broken})
    assert sorted(f["trial"] for f in res.failures) == [0, 1]
    assert all("step" in f["error"] and "NumericalError" in f["error"] for f in res.failures)


def test_every_planner_sees_the_same_sensor_noise(synthetic_world):
    """Planners draw from their own stream: the noise of every reading (reading minus
    truth at the cell read) is the same sequence whichever planner moved the team."""
    w = synthetic_world
    starts = starts_for(w, 4, 1)
    noise = []
    for planner in ("paper", "info-gain", "lookahead"):
        cfg = MissionConfig(horizon=6, planner=planner, robots_per_sensor=2)
        res = run_mission(w, cfg, starts, np.random.default_rng(3), np.random.default_rng(4))
        noise.append(res.readings - w.truth[res.paths, res.sensors])
    assert not np.array_equal(noise[0], 0)
    for other in noise[1:]:
        np.testing.assert_allclose(other, noise[0], rtol=0, atol=1e-15)


def test_phi_everywhere_is_computed_once_per_belief_state(synthetic_world, monkeypatch):
    """A benchmark regression check (counts and shapes, no timing): with the paper's
    planner, φ̂'s tables are read once per belief state, at every cell of every mission
    (T + 1 reads for T steps), and the planner's reads at its candidates come from that
    one; the scores are those of a lookup at every cell."""
    from aslap.sim.mission import run_missions

    w = synthetic_world
    E = w.latent_map.expectations_
    sizes = []
    evaluate = E.evaluate

    def counted(mean, sd):
        sizes.append(mean.shape)
        return evaluate(mean, sd)

    monkeypatch.setattr(E, "evaluate", counted)
    cfg = MissionConfig(horizon=6, planner="paper")
    B, N = 3, len(team_sensors(w.n_sensors, cfg.robots_per_sensor))
    starts = np.random.default_rng(4).integers(0, w.grid.n_cells, size=(B, N))
    res = run_missions(w, cfg, starts, [np.random.default_rng(b) for b in range(B)])
    assert sizes == [(w.n_sensors, B * w.grid.n_cells)] * (cfg.horizon + 1)
    monkeypatch.undo()
    # The last state's scores against a fresh lookup at every cell.
    for b in range(B):
        lat = res[b].latent
        ev = w.latent_map.latent_moments(lat._zmean, lat._zsd)
        mse = np.mean((ev.mean - w.latent_truth) ** 2)
        np.testing.assert_allclose(res[b].mse[-1], mse, rtol=1e-12)

import numpy as np

from aslap.config import ExperimentConfig, MissionConfig, ScenarioConfig
from aslap.sim.streams import trial_starts
from aslap.sweep import run_experiment


def small(workers):
    return ExperimentConfig(
        scenario=ScenarioConfig(seed=3, grid=(14, 16)),
        mission=MissionConfig(horizon=8),
        trials=4,
        workers=workers,
    )


def test_results_do_not_depend_on_worker_count(synthetic_world):
    a = run_experiment(synthetic_world, small(1))
    b = run_experiment(synthetic_world, small(2))
    np.testing.assert_array_equal(a.mse.to_numpy(), b.mse.to_numpy())
    assert list(a.mse.columns) == ["condition", "trial", "step", "mse"]
    assert len(a.mse) == 2 * 4 * 9


def test_summary_quantiles_and_paired_starts(synthetic_world):
    res = run_experiment(synthetic_world, small(1))
    wide = {
        c: res.mse[res.mse.condition == c]
        .pivot(index="trial", columns="step", values="mse")
        .to_numpy()
        for c in ("correlation", "independent")
    }
    for c, arr in wide.items():
        np.testing.assert_allclose(res.summary[c]["median"], np.median(arr, axis=0), rtol=1e-12)
        np.testing.assert_allclose(
            res.summary[c]["q25"], np.percentile(arr, 25, axis=0), rtol=1e-12
        )
        np.testing.assert_allclose(
            res.summary[c]["q75"], np.percentile(arr, 75, axis=0), rtol=1e-12
        )
    # Both conditions of a trial start from the same cells with the same first readings,
    # and h_s is first used at step 1: identical MSE at step 0, different later.
    np.testing.assert_array_equal(wide["correlation"][:, 0], wide["independent"][:, 0])
    assert not np.allclose(wide["correlation"][:, -1], wide["independent"][:, -1])
    assert res.summary["oracle_floor"] > 0


def test_trial_starts_are_seeded_and_uniform():
    a = trial_starts(50, 2, 4000, seed=1)
    np.testing.assert_array_equal(a, trial_starts(50, 2, 4000, seed=1))
    counts = np.bincount(a.ravel(), minlength=50)
    assert counts.min() > 100 and counts.max() < 220  # 160 expected per cell

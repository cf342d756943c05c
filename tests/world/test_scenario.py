"""Ground truth and the oracle floor against direct computations with scikit-learn."""

import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from aslap.config import ScenarioConfig
from aslap.world.scenario import build_world


def fixed_gp(model, noise):
    k = model.kernel
    kernel = ConstantKernel(k.amplitude, "fixed") * RBF(k.length_scale, "fixed")
    return GaussianProcessRegressor(kernel + WhiteKernel(noise, "fixed"), optimizer=None)


def test_ground_truth_is_the_gp_regression_of_every_sample(synthetic_world):
    """Each field's truth at the cell centres: the GP posterior mean given all survey
    samples (the world pools samples 1/32 of a length scale apart first, exact up to
    (1/32)²), here against scikit-learn on the raw samples."""
    w = synthetic_world
    xy = w.survey.xy
    for k, truth in ((w.latent, w.latent_truth), (w.observables[0], w.truth[:, 0])):
        model = w.latent_spatial if k == w.latent else w.spatial[0]
        y = w.scalers[k].transform(w.survey.column(k))
        gp = fixed_gp(model, model.noise).fit(xy, y - model.mean)
        direct = model.mean + gp.predict(w.grid.centres)
        assert np.abs(direct - truth).max() < 5e-3 * np.ptp(direct)


def test_oracle_floor_is_g_of_the_true_observables(synthetic_world):
    w = synthetic_world
    g = w.latent_map
    gp = fixed_gp(g.model_, g.model_.noise).fit(g.X_, g.y_ - g.model_.mean)
    direct = np.mean((g.model_.mean + gp.predict(w.truth) - w.latent_truth) ** 2)
    assert abs(direct - w.oracle_floor()) < 1e-9


def test_a_world_read_from_the_cache_is_the_computed_one_to_the_bit(monkeypatch):
    """The ground truth's dense solves and g's table decompositions read back from the
    user cache (aslap.gp.arrays) are those a build with that cache off computes."""
    cfg = ScenarioConfig(data="synthetic", seed=3, grid=(14, 16))
    build_world(cfg)  # fills the cache (or finds it filled)
    cached = build_world(cfg)
    monkeypatch.setenv("ASLAP_ARRAY_CACHE", "0")
    fresh = build_world(cfg)
    assert cached.truth.tobytes() == fresh.truth.tobytes()
    assert cached.latent_truth.tobytes() == fresh.latent_truth.tobytes()
    a, b = cached.latent_map.expectations_, fresh.latent_map.expectations_
    for (core_a, fa), (core_b, fb) in zip(a.decompositions_, b.decompositions_, strict=True):
        assert core_a.tobytes() == core_b.tobytes()
        assert all(x.tobytes() == y.tobytes() for x, y in zip(fa, fb, strict=True))

"""ResidualModel recovers a known error structure of h_s from data."""

import numpy as np

from aslap.models.correlation import CorrelationModel, ResidualModel


def gp_sample(rng, xy, length_scale, features=400):
    """A unit-variance squared-exponential GP sample by random Fourier features."""
    w = rng.normal(0.0, 1.0 / length_scale, size=(features, 2))
    b = rng.uniform(0, 2 * np.pi, features)
    return np.sqrt(2.0 / features) * np.cos(xy @ w.T + b).sum(axis=1)


def test_place_fraction_and_length_scale_are_recovered():
    rng = np.random.default_rng(0)
    # A lawnmower track over 200 m × 200 m, a sample every metre.
    legs = [
        np.c_[np.full(200, x), np.arange(200.0)[:: 1 if k % 2 == 0 else -1]]
        for k, x in enumerate(np.arange(5.0, 200.0, 10.0))
    ]
    xy = np.vstack(legs)
    zs = 0.5 + 0.15 * gp_sample(rng, xy, 60.0)
    rho, ell, sd = 0.8, 15.0, 0.05
    err = sd * (
        np.sqrt(rho) * gp_sample(rng, xy, ell) + np.sqrt(1 - rho) * rng.normal(size=len(xy))
    )
    zt = 0.2 + 0.8 * zs + err
    Z = np.c_[zs, zt]
    h = CorrelationModel().fit(Z, 0, rng)
    model = ResidualModel.fit(h, Z, xy, 1, rng)
    assert abs(model.place_fraction - rho) < 0.1
    assert ell / 1.4 < model.length_scale < ell * 1.4

import numpy as np
import pytest

from aslap.models.correlation import CorrelationModel


@pytest.fixture(scope="module")
def linear_history():
    """z1 uniform; z2 = 0.8 - 0.6 z1 + N(0, 0.04²); z3 independent of z1."""
    rng = np.random.default_rng(0)
    z1 = rng.uniform(0, 1, 6000)
    z2 = 0.8 - 0.6 * z1 + rng.normal(0, 0.04, 6000)
    z3 = rng.uniform(0, 1, 6000)
    return np.c_[z1, z2, z3]


def test_recovers_linear_relation_and_spread(linear_history):
    h = CorrelationModel(bins=20).fit(linear_history, 0, np.random.default_rng(1))
    assert h.targets_ == (1, 2)
    z = np.linspace(0.1, 0.9, 9)
    mean, var = h.predict(z)
    np.testing.assert_allclose(mean[:, 0], 0.8 - 0.6 * z, atol=0.01)
    np.testing.assert_allclose(np.sqrt(var[:, 0]), 0.04, atol=0.006)
    # An independent field: mean 0.5 and spread 1/√12 whatever the reading.
    np.testing.assert_allclose(mean[:, 1], 0.5, atol=0.03)
    np.testing.assert_allclose(np.sqrt(var[:, 1]), 1 / np.sqrt(12), atol=0.02)


def test_refine_moves_toward_new_colocated_readings(linear_history):
    """History: z2 = 0.8 - 0.6 z1. The mission's lake has z2 = 0.95 - 0.6 z1; once it has
    contributed as many co-located pairs as the history, h's mean has moved halfway."""
    hist = linear_history[:1000]
    h = CorrelationModel(bins=20).fit(hist, 0, np.random.default_rng(1))
    z = np.linspace(0.1, 0.9, 9)
    before, _ = h.predict(z)
    rng = np.random.default_rng(2)
    zs = rng.uniform(0, 1, 1000)
    pairs = [(a, 1, 0.95 - 0.6 * a + rng.normal(0, 0.04)) for a in zs]
    h2 = h.refine(pairs)
    after, _ = h2.predict(z)
    np.testing.assert_allclose(after[:, 0] - before[:, 0], 0.075, atol=0.02)
    # refine returns a new model: the original is untouched.
    np.testing.assert_array_equal(h.predict(z)[0], before)
    # The other target is not affected by pairs naming target 1.
    np.testing.assert_allclose(after[:, 1], before[:, 1], atol=1e-12)


def test_needs_two_fields():
    with pytest.raises(ValueError, match="S ≥ 2"):
        CorrelationModel().fit(np.zeros((10, 1)), 0, np.random.default_rng(0))


def test_predict_many_equals_predict_of_each_refined_copy(linear_history):
    h = CorrelationModel(bins=20).fit(linear_history, 1, np.random.default_rng(3))
    rng = np.random.default_rng(8)
    copies = [h, h.refine([(0.4, 0, 0.9)] * 30), h.refine([(0.05, 0, 0.1)] * 3)]
    z = rng.uniform(-0.2, 1.2, size=3)
    m, v = CorrelationModel.predict_many(copies, z, 0)
    for b, model in enumerate(copies):
        mb, vb = model.predict(z[b : b + 1])
        assert m[b] == pytest.approx(mb[0, 0], abs=1e-12)
        assert v[b] == pytest.approx(vb[0, 0], abs=1e-12)

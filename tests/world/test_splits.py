import numpy as np
import pytest

from aslap.errors import InputError
from aslap.world.splits import fit_mask, track_legs


def lawnmower(legs=8, per_leg=120, jitter=0.3, seed=0):
    rng = np.random.default_rng(seed)
    parts = []
    for k in range(legs):
        y = np.linspace(0.0, 120.0, per_leg)[:: 1 if k % 2 == 0 else -1]
        parts.append(np.c_[np.full(per_leg, 12.0 * k), y])
        if k < legs - 1:  # a short turn to the next leg
            end = parts[-1][-1]
            parts.append(np.c_[end[0] + np.linspace(2, 10, 5), np.full(5, end[1])])
    xy = np.vstack(parts)
    return xy + rng.normal(0.0, jitter, xy.shape)


def test_legs_of_a_lawnmower_track_are_found():
    xy = lawnmower()
    legs = track_legs(xy)
    assert legs.max() + 1 == 8
    assert (np.diff(legs) >= 0).all()  # numbered along the track
    # Every leg is one straight line: away from its turns its samples share one x.
    for k in range(8):
        x = xy[legs == k, 0]
        assert np.ptp(x[6 : len(x) - 6]) < 3.0


def test_fit_masks():
    xy = lawnmower()
    legs = track_legs(xy)
    mask = fit_mask(xy, "legs")
    np.testing.assert_array_equal(mask, legs % 2 == 0)
    half = fit_mask(xy, "halves")
    # One side of the median along the longer extent (here y).
    assert abs(half.mean() - 0.5) < 0.01 and xy[half, 1].max() <= xy[~half, 1].min()
    assert fit_mask(xy, "none").all()
    with pytest.raises(InputError, match="leaves .* at least 100"):
        fit_mask(xy[:150], "halves")
    with pytest.raises(InputError, match="single leg"):
        fit_mask(xy[:100], "legs")

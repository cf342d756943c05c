import numpy as np
import pytest

from aslap.world.metrics import mse


def test_mse_closed_form_and_shapes():
    assert mse(np.array([0.0, 1.0, 2.0]), np.array([1.0, 1.0, 4.0])) == pytest.approx(5.0 / 3.0)
    with pytest.raises(ValueError, match=r"shape \(n,\)"):
        mse(np.zeros(3), np.zeros((3, 1)))

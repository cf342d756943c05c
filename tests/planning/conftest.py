"""The planning tests' shared state: a belief after a few readings, with and without
h_s."""

import numpy as np
import pytest

from aslap.config import MissionConfig
from tests.planning.test_contract import belief_after_readings


@pytest.fixture(params=[True, False], ids=["correlation", "independent"])
def state(request, synthetic_world):
    cfg = MissionConfig(horizon=6, correlation=request.param, planner="info-gain")
    starts = np.random.default_rng(2).integers(0, synthetic_world.grid.n_cells, size=(2, 2))
    team, belief, pos = belief_after_readings(synthetic_world, cfg, starts)
    return synthetic_world, team, belief, pos

"""A small synthetic model, fitted once, and helpers to build readings."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from aslap.config import ScenarioConfig
from aslap.field.model import Model

SCENARIO = ScenarioConfig(data="synthetic", seed=3, grid=(14, 16))


@pytest.fixture(scope="session")
def model_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("model")
    Model.fit(SCENARIO).save(folder)
    return folder


@pytest.fixture(scope="session")
def model(model_dir):
    return Model.load(model_dir)


def centre_start(model: Model) -> tuple[float, float]:
    lat, lon = model.cell_degrees([model.world.grid.center_cell()])
    return float(lat[0]), float(lon[0])


def readings_at(model: Model, session, t: float) -> pd.DataFrame:
    """Each robot's true reading at its current waypoint, at time t."""
    w = model.world
    cells = session.waypoints
    lat, lon = model.cell_degrees(cells)
    values = [
        w.scalers[w.observables[k]].inverse(w.truth[c, k])
        for c, k in zip(cells, session.team.sensors, strict=True)
    ]
    return pd.DataFrame(
        {"robot": np.arange(len(cells)), "time": t, "lat": lat, "lon": lon, "value": values}
    )

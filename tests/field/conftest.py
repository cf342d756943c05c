"""Helpers to build readings (the model fixtures are in tests/conftest.py)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from aslap.field.model import Model
from tests.conftest import FIELD_SCENARIO as SCENARIO  # noqa: F401  (the field tests import it here)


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

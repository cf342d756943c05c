"""Finished runs to report on, made once per test session: a one-setting experiment, a
two-setting sweep (the planner swept), a field session three steps in, and a small
experiment on a survey whose column names are HTML (issue 16)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from tests.conftest import renamed_synthetic_log

from aslap.cli import main

GRID = ["--grid", "14x16", "--seed", "3", "--workers", "1"]

SWEEP = """
[scenario]
data = "synthetic"
grid = [14, 16]
seed = 3

[mission]
horizon = 12

[experiment]
trials = 3

[sweep]
"mission.planner" = ["paper", "info-gain"]
"""


@pytest.fixture(scope="session")
def experiment_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "exp"
    args = ["experiment", *GRID, "--trials", "3", "--horizon", "12", "--out", str(out)]
    assert main(args) == 0
    return out


@pytest.fixture(scope="session")
def sweep_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("report")
    (base / "sweep.toml").write_text(SWEEP)
    out = base / "sweep"
    args = ["experiment", "--config", str(base / "sweep.toml"), "--workers", "1"]
    assert main([*args, "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="session")
def session_run(tmp_path_factory, model_dir, model):
    from aslap.field.store import new_session, step_session

    base = tmp_path_factory.mktemp("report")
    lat, lon = model.cell_degrees([model.world.grid.center_cell()])
    start = (float(lat[0]), float(lon[0]))
    sess = new_session(base / "s", model_dir, team="z1:1,z2:1", starts=[start, start])
    w = model.world
    for t in range(3):
        cells = sess.waypoints
        wlat, wlon = model.cell_degrees(cells)
        values = [
            w.scalers[w.observables[k]].inverse(w.truth[c, k])
            for c, k in zip(cells, sess.team.sensors, strict=True)
        ]
        frame = pd.DataFrame(
            {
                "robot": np.arange(len(cells)),
                "time": float(t),
                "lat": wlat,
                "lon": wlon,
                "value": values,
            }
        )
        frame.to_csv(base / f"r{t}.csv", index=False)
        sess, _, _ = step_session(base / "s", base / f"r{t}.csv")
    return base / "s"


# Column names a person could type that HTML would read as markup: a link, an image whose
# onerror would run, bold, an entity and a plotly hover-template field.
HOSTILE_OBSERVABLES = ('<a href="http://x">bad</a>', "<img src=x onerror=window.__pwned=1>")
HOSTILE_LATENT = "phi & <b>bold</b> 100% %{x}"


@pytest.fixture(scope="session")
def hostile_run(tmp_path_factory):
    """A 2-trial, 4-step experiment on the synthetic survey (every 4th sample) written as
    a CSV whose observables and latent are :data:`HOSTILE_OBSERVABLES` and
    :data:`HOSTILE_LATENT`."""
    base = tmp_path_factory.mktemp("hostile")
    renamed_synthetic_log(base / "log.csv", HOSTILE_OBSERVABLES, HOSTILE_LATENT)
    out = base / "exp"
    args = ["experiment", "--data", str(base / "log.csv"), "--grid", "8x9", "--workers", "1"]
    args += ["--observables", ",".join(HOSTILE_OBSERVABLES), "--latent", HOSTILE_LATENT]
    assert main([*args, "--trials", "2", "--horizon", "4", "--out", str(out)]) == 0
    return out

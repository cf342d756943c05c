"""A session's maps (issue 11A): the live belief, the fixes, the readings."""

import json

import numpy as np
import pandas as pd
import rasterio
import xarray as xr

from aslap.field.store import new_session, open_session, step_session

from .conftest import centre_start, readings_at


def test_session_maps_show_the_belief_tracks_and_readings(tmp_path, model_dir, model):
    start = centre_start(model)
    sess = new_session(tmp_path / "s", model_dir, team="z1:1,z2:1", starts=[start, start])
    for t in range(3):
        frame = readings_at(model, sess, float(t))
        frame.to_csv(tmp_path / f"r{t}.csv", index=False)
        sess, _, _ = step_session(tmp_path / "s", tmp_path / f"r{t}.csv")
    maps = tmp_path / "s" / "maps"
    g = model.world.grid
    rr = g.shape[0] - 1 - g.rowcol[:, 0]
    mean, sd = open_session(tmp_path / "s")[0].latent()
    with rasterio.open(maps / "phi-mean.tif") as src:
        np.testing.assert_array_equal(src.read(1)[rr, g.rowcol[:, 1]], mean)
    with rasterio.open(maps / "phi-sd.tif") as src:
        np.testing.assert_array_equal(src.read(1)[rr, g.rowcol[:, 1]], sd)
    log = pd.read_csv(tmp_path / "s" / "readings.csv")
    samples = json.loads((maps / "samples.geojson").read_text())["features"]
    assert [f["geometry"]["coordinates"] for f in samples] == log[["lon", "lat"]].values.tolist()
    tracks = json.loads((maps / "tracks.geojson").read_text())["features"]
    for r, f in enumerate(tracks):
        coords = np.array(f["geometry"]["coordinates"])
        np.testing.assert_allclose(coords[0], start[::-1])  # from the start, [lon, lat]
        mine = log[log.robot == r].sort_values("time")
        # one vertex per cell entered: the fixes whose cell differs from the one before
        cells = [sess.start_cells[r], *mine["cell"]]
        entered = mine[[a != b for a, b in zip(cells[1:], cells[:-1], strict=True)]]
        assert 0 < len(entered) < len(mine)
        np.testing.assert_array_equal(coords[1:], entered[["lon", "lat"]].to_numpy())
    with xr.open_dataset(maps / "belief.nc") as ds:
        assert ds["step"].values.tolist() == [0, 1, 2]  # the beliefs the plans were made on
        last = ds["phi_mean"].values[-1][rr, g.rowcol[:, 1]]
        np.testing.assert_allclose(last, mean, rtol=1e-12)

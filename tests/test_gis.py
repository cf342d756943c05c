"""GIS outputs (issue 11A): rasters checked with rasterio, vectors by parsing and
reprojecting them, the NetCDF with xarray, all against the mission's own belief."""

import json

import numpy as np
import pytest
import shapely
from pyproj import CRS, Transformer

from aslap.config import MissionConfig
from aslap.gis import raster_transform
from aslap.sim.experiment import trial_rng
from aslap.world.grid import survey_region

rasterio = pytest.importorskip("rasterio")
xr = pytest.importorskip("xarray")


@pytest.fixture(scope="module")
def mission(tmp_path_factory, synthetic_world):
    from aslap.gis import write_mission_maps
    from aslap.sim.mission import run_mission

    world = synthetic_world
    starts = np.full(2, world.grid.center_cell())
    result = run_mission(world, MissionConfig(horizon=8), starts, trial_rng(3, 0), record=True)
    maps = tmp_path_factory.mktemp("sim") / "maps"
    write_mission_maps(maps, world, result)
    return maps, world, result


def test_rasters_are_cogs_on_the_grid_with_the_belief(mission):
    maps, world, result = mission
    g, h, sc = world.grid, result.history, world.scalers
    expected = {
        "phi": (
            sc["phi"].inverse(h["mean"][-1]),
            np.sqrt(sc["phi"].inverse_variance(h["var"][-1])),
        ),
        "z1": (
            sc["z1"].inverse(h["zmean"][-1, 0]),
            np.sqrt(sc["z1"].inverse_variance(h["zvar"][-1, 0])),
        ),
        "z2": (
            sc["z2"].inverse(h["zmean"][-1, 1]),
            np.sqrt(sc["z2"].inverse_variance(h["zvar"][-1, 1])),
        ),
    }
    for name, (mean, sd) in expected.items():
        for what, values in (("mean", mean), ("sd", sd)):
            with rasterio.open(maps / f"{name}-{what}.tif") as src:
                assert src.tags(ns="IMAGE_STRUCTURE")["LAYOUT"] == "COG"
                assert CRS.from_user_input(src.crs.to_wkt()) == CRS.from_user_input(
                    world.survey.crs
                )
                assert src.transform == raster_transform(g)
                assert src.dtypes == ("float64",) and np.isnan(src.nodata)
                assert src.descriptions[0].startswith(name) and src.units[0]
                img = src.read(1)
            np.testing.assert_array_equal(~np.isnan(img), g.water[::-1])
            # The cell (row r from the south, col c) is raster row rows − 1 − r.
            rr = g.shape[0] - 1 - g.rowcol[:, 0]
            np.testing.assert_array_equal(img[rr, g.rowcol[:, 1]], values)


def test_tracks_and_samples_are_rfc7946_and_inside_the_area(mission):
    maps, world, result = mission
    to_m = Transformer.from_crs("EPSG:4326", world.survey.crs, always_xy=True)
    region = survey_region(world.survey.xy)
    tracks = json.loads((maps / "tracks.geojson").read_text())
    assert [f["properties"] for f in tracks["features"]] == [
        {"robot": 0, "sensor": "z1"},
        {"robot": 1, "sensor": "z2"},
    ]
    for r, f in enumerate(tracks["features"]):
        assert f["geometry"]["type"] == "LineString"
        lon, lat = np.array(f["geometry"]["coordinates"]).T
        assert (np.abs(lat) < 90).all() and (lat > 45).all() and (lon < -73).all()  # [lon, lat]
        x, y = to_m.transform(lon, lat)
        np.testing.assert_allclose(np.c_[x, y], world.grid.centres[result.paths[:, r]], atol=1e-6)
        assert shapely.contains_xy(region, x, y).all()
    samples = json.loads((maps / "samples.geojson").read_text())["features"]
    T1, N = result.paths.shape
    assert len(samples) == T1 * N
    for f in samples:
        p = f["properties"]
        name = world.observables[p["robot"]]
        z = result.readings[p["step"], p["robot"]]
        assert p["value"] == pytest.approx(float(world.scalers[name].inverse(z)), rel=1e-12)
        assert p["sensor"] == name


def test_belief_nc_is_cf_and_matches_the_belief(mission):
    maps, world, result = mission
    g, h, sc = world.grid, result.history, world.scalers
    with xr.open_dataset(maps / "belief.nc") as ds:
        assert ds.attrs["Conventions"].startswith("CF-")
        assert ds["phi_mean"].attrs["grid_mapping"] == "crs"
        assert CRS.from_cf(ds["crs"].attrs) == CRS.from_user_input(world.survey.crs)
        assert ds.sizes == {"step": 9, "y": g.shape[0], "x": g.shape[1], "robot": 2}
        np.testing.assert_allclose(
            ds["x"].values, g.origin[0] + (np.arange(g.shape[1]) + 0.5) * g.cell[0]
        )
        rr = g.shape[0] - 1 - g.rowcol[:, 0]
        for t in (0, 4, 8):
            np.testing.assert_array_equal(
                ds["phi_mean"].values[t][rr, g.rowcol[:, 1]], sc["phi"].inverse(h["mean"][t])
            )
            np.testing.assert_array_equal(
                ds["z2_var"].values[t][rr, g.rowcol[:, 1]],
                sc["z2"].inverse_variance(h["zvar"][t, 1]),
            )
        # What a report needs besides the belief: the truth and where the robots were.
        np.testing.assert_array_equal(
            ds["phi_truth"].values[rr, g.rowcol[:, 1]], sc["phi"].inverse(world.latent_truth)
        )
        np.testing.assert_array_equal(
            ds["z1_truth"].values[rr, g.rowcol[:, 1]], sc["z1"].inverse(world.truth[:, 0])
        )
        assert np.isnan(ds["phi_truth"].values[~g.water[::-1]]).all()
        for r in range(2):
            np.testing.assert_array_equal(
                ds["robot_x"].values[:, r], g.centres[result.paths[:, r], 0]
            )
            np.testing.assert_array_equal(
                ds["robot_y"].values[:, r], g.centres[result.paths[:, r], 1]
            )
        sensors = [v.decode() for v in ds["robot_sensor"].values]
        assert sensors == [world.observables[k] for k in result.sensors]


def test_an_experiment_maps_a_seed_chosen_trial_and_records_it(tmp_path):
    import dataclasses

    from aslap.cli import main
    from aslap.config import ScenarioConfig
    from aslap.sim.experiment import plan_rng, trial_starts
    from aslap.sim.mission import run_mission
    from aslap.world.scenario import build_world

    out = tmp_path / "x"
    args = ["--seed", "5", "--grid", "8x9", "--horizon", "6", "--trials", "4", "--workers", "1"]
    assert main(["experiment", *args, "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    k = summary["maps"]["trial"]
    assert 0 <= k < 4 and summary["maps"]["folder"] == "maps"
    world = build_world(ScenarioConfig(seed=5, grid=(8, 9)))
    starts = trial_starts(world.grid.n_cells, 2, 4, 5)[k]
    for cond in ("correlation", "independent"):
        cfg = dataclasses.replace(MissionConfig(horizon=6), correlation=cond == "correlation")
        res = run_mission(world, cfg, starts, trial_rng(5, k), plan_rng(5, k), record=True)
        # The trial is the experiment's own: the same MSE curve as in mse.csv.
        import pandas as pd

        rows = pd.read_csv(out / "mse.csv")
        got = rows[(rows.condition == cond) & (rows.trial == k)].sort_values("step")["mse"]
        np.testing.assert_allclose(got.to_numpy(), res.mse, rtol=1e-9)
        with rasterio.open(out / "maps" / cond / "phi-mean.tif") as src:
            img = src.read(1)
        g = world.grid
        rr = g.shape[0] - 1 - g.rowcol[:, 0]
        expected = world.scalers["phi"].inverse(res.history["mean"][-1])
        np.testing.assert_array_equal(img[rr, g.rowcol[:, 1]], expected)

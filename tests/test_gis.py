"""GIS outputs (issue 11A): rasters checked with rasterio, vectors by parsing and
reprojecting them, the NetCDF with xarray, all against the mission's own belief; and
(issue 16) a sonde's own column names (``Temp °C``) inside every file, slugs outside."""

import hashlib
import json
import re

import numpy as np
import pytest
import rasterio
import shapely
import xarray as xr
from pyproj import CRS, Transformer

from aslap.config import MissionConfig
from aslap.gis import raster_transform
from aslap.sim.streams import trial_rng
from aslap.world.grid import survey_region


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
        sensors = ds["robot_sensor"].values.tolist()
        assert sensors == [world.observables[k] for k in result.sensors]
        assert all(type(v) is str for v in sensors)


def test_an_experiment_maps_a_seed_chosen_trial_and_records_it(tmp_path):
    import dataclasses

    from aslap.cli import main
    from aslap.config import ScenarioConfig
    from aslap.sim.mission import run_mission
    from aslap.sim.streams import plan_rng, trial_starts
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


def _hash6(name: str) -> str:
    return hashlib.sha256(name.encode("utf-8")).hexdigest()[:6]


# A sonde log as Windows writes it (cp1252: ° and µ are single bytes), and one in UTF-8
# with O₂ (not in cp1252) whose slug clashes with a column called o2.
LOGS = {
    "cp1252": (
        {"field.temp_c": "Temp °C", "field.spcond_u": "Cond µS/cm", "field.orp": "orp"},
        ["Temp °C", "Cond µS/cm"],
        "orp",
        {
            "Temp °C": ("temp-c", "temp_c"),
            "Cond µS/cm": ("cond-us-cm", "cond_us_cm"),
            "orp": ("orp", "orp"),
        },
    ),
    "utf-8": (
        {"field.odo_percsat": "O₂ %", "field.odo_m": "o2", "field.temp_c": "Temp °C"},
        ["O₂ %", "o2"],
        "Temp °C",
        {
            "O₂ %": (f"o2-{_hash6('O₂ %')}", f"o2_{_hash6('O₂ %')}"),
            "o2": ("o2", "o2"),
            "Temp °C": ("temp-c", "temp_c"),
        },
    ),
}


@pytest.mark.parametrize("encoding", list(LOGS))
def test_a_sonde_log_with_unit_symbols_in_its_names_is_mapped_under_slugs(
    encoding, lac_hertel_csv, tmp_path, capsys
):
    import pandas as pd

    from aslap.cli import main
    from aslap.gis import units_of

    renames, observables, latent, expected = LOGS[encoding]
    log = tmp_path / "log.txt"
    frame = pd.read_csv(lac_hertel_csv).iloc[::8].rename(columns=renames)
    frame.to_csv(log, index=False, encoding=encoding)
    out = tmp_path / "run"
    args = ["--observables", ",".join(observables), "--latent", latent]
    args += ["--grid", "8x9", "--horizon", "4", "--out", str(out)]
    assert main(["simulate", "--data", str(log), *args]) == 0
    assert "Traceback" not in capsys.readouterr().err
    maps = out / "maps"
    names = [latent, *observables]
    files = {f"{expected[n][0]}-{w}.tif" for n in names for w in ("mean", "sd")}
    assert sorted(p.name for p in maps.iterdir()) == sorted(
        files | {"belief.nc", "tracks.geojson", "samples.geojson"}
    )
    assert sorted(p.name for p in out.iterdir()) == ["maps", "mission.json", "mission.png"]
    for name in names:
        for what, stat in (("mean", "mean"), ("sd", "standard deviation")):
            with rasterio.open(maps / f"{expected[name][0]}-{what}.tif") as src:
                assert src.descriptions == (f"{name} {stat}",)
                assert src.tags(1)["quantity"] == name
                assert src.units == (units_of(name),)
    doc = json.loads((out / "mission.json").read_text(encoding="utf-8"))
    team = [r["sensor"] for r in doc["robots"]]
    assert sorted(team) == sorted(observables)
    assert doc["world"]["latent"] == latent
    with xr.open_dataset(maps / "belief.nc", engine="scipy") as ds:
        assert ds["robot_sensor"].values.tolist() == team
        for name in names:
            stem = expected[name][1]
            assert re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", stem)
            for what, stat in (("mean", "mean"), ("var", "variance"), ("truth", "truth")):
                attrs = ds[f"{stem}_{what}"].attrs
                assert attrs["long_name"] == f"{name} {stat}" and attrs["quantity"] == name
            assert ds[f"{stem}_mean"].attrs["units"] == units_of(name)
    tracks = json.loads((maps / "tracks.geojson").read_text(encoding="utf-8"))
    assert [f["properties"]["sensor"] for f in tracks["features"]] == team
    samples = json.loads((maps / "samples.geojson").read_text(encoding="utf-8"))["features"]
    assert [f["properties"]["sensor"] for f in samples[: len(team)]] == team


def test_a_simulate_that_fails_writing_maps_leaves_the_run_before_as_it_was(
    tmp_path, monkeypatch, capsys
):
    import aslap.gis.missions
    from aslap.cli import main

    out = tmp_path / "run"
    (out / "maps").mkdir(parents=True)  # a run before: its maps, figure and mission.json
    for name in ("maps/phi-mean.tif", "maps/belief.nc", "mission.png", "mission.json"):
        (out / name).write_bytes(f"the run before: {name}".encode())

    def snapshot():
        return {
            str(p.relative_to(tmp_path)): p.is_file() and p.read_bytes()
            for p in tmp_path.rglob("*")
        }

    before = snapshot()

    def broken(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(aslap.gis.missions, "write_netcdf", broken)  # where the maps read it
    capsys.readouterr()
    # after the rasters and GeoJSON: one error line, exit 1 (the system's fault)
    assert main(["simulate", "--grid", "8x9", "--horizon", "3", "--out", str(out)]) == 1
    assert capsys.readouterr().err.strip().splitlines() == ["error: No space left on device"]
    assert snapshot() == before  # no stage beside maps/, nothing of the new run

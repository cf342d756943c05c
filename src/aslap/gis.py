"""Results as GIS tools open them: GeoTIFF rasters, GeoJSON vectors, CF NetCDF.

DESIGN.md's conventions: rasters are Cloud-Optimized GeoTIFFs in the world's CRS (UTM
for surveys) with nodata outside the water and band descriptions and units set, one
mean and one sd raster per quantity, in physical units; vectors are RFC 7946 GeoJSON
(WGS 84, [lon, lat]): one LineString per robot (``tracks.geojson``) and one Point per
reading (``samples.geojson``); the belief over steps goes to ``belief.nc`` (CF-1.8,
the CRS as a grid mapping). rasterio (its wheels carry GDAL) writes the rasters, xarray
the NetCDF.

The grid's row 0 is its southern row; a raster's row 0 is its northern one, so rows are
flipped on the way out.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pyproj import CRS, Transformer

from aslap.io import atomic_write, clear_temporaries
from aslap.world.grid import Grid

Array = NDArray[np.float64]

# Units of the quantities sonde logs name (YSI EXO column names); others get the column
# name itself as their unit ("units of <column>").
UNITS = {
    "temp_c": "degC",
    "ph": "pH",
    "orp": "mV",
    "spcond_u": "uS/cm",
    "cond_u": "uS/cm",
    "odo_m": "mg/L",
    "odo_sat": "%",
    "turbidity_ntu": "NTU",
    "depth_m": "m",
    "chlorophyll_rfu": "RFU",
    "bga_pc_rfu": "RFU",
}


def units_of(name: str) -> str:
    return UNITS.get(name.lower(), f"units of {name}")


@dataclass(frozen=True)
class Layer:
    """One quantity's belief at the water cells, physical units: mean and sd (n,)."""

    name: str
    mean: Array
    sd: Array


def raster_transform(grid: Grid):
    """The affine transform of the grid as a north-up raster."""
    from affine import Affine  # rasterio's own dependency

    x0, y0 = grid.origin
    dx, dy = grid.cell
    return Affine(dx, 0.0, x0, 0.0, -dy, y0 + grid.shape[0] * dy)


def to_raster(grid: Grid, values: Array) -> Array:
    """Per-cell values (n,) as a north-up image (rows, cols), NaN off the water."""
    return grid.to_image(values)[::-1].copy()


def write_geotiff(path: Path, grid: Grid, crs: str, values: Array, description: str, unit: str):
    """One band, float64, NaN nodata, as a Cloud-Optimized GeoTIFF (written to a
    temporary file and renamed into place)."""
    import rasterio
    from rasterio.io import MemoryFile

    img = to_raster(grid, values)
    profile = {
        "driver": "GTiff",
        "height": img.shape[0],
        "width": img.shape[1],
        "count": 1,
        "dtype": "float64",
        "crs": CRS.from_user_input(crs).to_wkt(),
        "transform": raster_transform(grid),
        "nodata": np.nan,
    }
    with MemoryFile() as mem:
        with mem.open(**profile) as tmp:
            tmp.write(img, 1)
            tmp.set_band_description(1, description)
            tmp.units = (unit,)

        def write(p: Path) -> None:
            with mem.open() as src, rasterio.open(p, "w", **_cog_profile(src)) as dst:
                dst.write(src.read(1), 1)
                dst.set_band_description(1, description)
                dst.units = (unit,)

        atomic_write(path, write)


def _cog_profile(src) -> dict:
    profile = dict(src.profile)
    profile.update(driver="COG", compress="deflate", predictor=3, blocksize=256)
    for key in ("blockxsize", "blockysize", "tiled", "interleave"):
        profile.pop(key, None)
    return profile


def write_rasters(folder: Path, grid: Grid, crs: str, layers: list[Layer]) -> list[Path]:
    """``<name>-mean.tif`` and ``<name>-sd.tif`` for each layer."""
    out = []
    for layer in layers:
        unit = units_of(layer.name)
        for what, values in (("mean", layer.mean), ("sd", layer.sd)):
            path = folder / f"{layer.name}-{what}.tif"
            desc = f"{layer.name} {'mean' if what == 'mean' else 'standard deviation'}"
            write_geotiff(path, grid, crs, values, desc, unit)
            out.append(path)
    return out


def _to_lonlat(crs: str, xy: Array) -> Array:
    tf = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    lon, lat = tf.transform(xy[:, 0], xy[:, 1])
    return np.c_[lon, lat]


def tracks_geojson(grid: Grid, crs: str, paths: NDArray[np.int64], sensors: list[str]) -> dict:
    """One LineString per robot through its cells' centres (paths (T+1, N))."""
    feats = []
    for r in range(paths.shape[1]):
        coords = _to_lonlat(crs, grid.centres[paths[:, r]])
        if len(coords) == 1:  # a LineString needs two positions
            coords = np.vstack([coords, coords])
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": coords.tolist()},
                "properties": {"robot": r, "sensor": sensors[r]},
            }
        )
    return {"type": "FeatureCollection", "features": feats}


def samples_geojson(crs: str, xy: Array, props: list[dict]) -> dict:
    """One Point per reading at positions xy (k, 2) with the given properties."""
    coords = _to_lonlat(crs, xy)
    return {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": c.tolist()},
                "properties": p,
            }
            for c, p in zip(coords, props, strict=True)
        ],
    }


def write_geojson(path: Path, doc: dict) -> None:
    text = json.dumps(doc, allow_nan=False)
    atomic_write(path, lambda p: p.write_text(text + "\n", encoding="utf-8"))


def write_netcdf(
    path: Path,
    grid: Grid,
    crs: str,
    steps: NDArray[np.int64],
    history: dict[str, tuple],
    truth: dict[str, Array] | None = None,
    robots: tuple[Array, list[str]] | None = None,
) -> None:
    """``history``: name → (mean (T, n), variance (T, n)), physical units; written as
    ``<name>_mean`` and ``<name>_var`` over (step, y, x) with the CRS as grid mapping.

    A simulated mission also knows ``truth`` (name → (n,), written as ``<name>_truth``
    over (y, x)) and where its robots were: ``robots`` = (positions (T, N, 2) in the
    CRS's metres, each robot's sensor), written as ``robot_x`` and ``robot_y`` over
    (step, robot) with ``robot_sensor`` over (robot)."""
    import xarray as xr

    rows, cols = grid.shape
    x = grid.origin[0] + (np.arange(cols) + 0.5) * grid.cell[0]
    y = (grid.origin[1] + (np.arange(rows) + 0.5) * grid.cell[1])[::-1]  # north first
    cf = CRS.from_user_input(crs).to_cf()
    data = {}
    for name, (mean, var) in history.items():
        unit = units_of(name)
        for what, values, u in (("mean", mean, unit), ("var", var, f"({unit})^2")):
            cube = np.stack([to_raster(grid, v) for v in np.asarray(values)])
            data[f"{name}_{what}"] = (
                ("step", "y", "x"),
                cube,
                {
                    "long_name": f"{name} {'mean' if what == 'mean' else 'variance'}",
                    "units": u,
                    "grid_mapping": "crs",
                },
            )
    for name, values in (truth or {}).items():
        data[f"{name}_truth"] = (
            ("y", "x"),
            to_raster(grid, np.asarray(values, dtype=np.float64)),
            {"long_name": f"{name} truth", "units": units_of(name), "grid_mapping": "crs"},
        )
    coords = {}
    if robots is not None:
        xy, sensors = robots
        for k, axis in enumerate("xy"):
            data[f"robot_{axis}"] = (
                ("step", "robot"),
                np.asarray(xy[..., k], dtype=np.float64),
                {"long_name": f"robot position, {axis}", "units": "m"},
            )
        data["robot_sensor"] = (("robot",), np.array(sensors, dtype="S"), {})
        coords["robot"] = ("robot", np.arange(len(sensors), dtype=np.int32))
    ds = xr.Dataset(
        data,
        coords={
            **coords,
            "step": ("step", np.asarray(steps, dtype=np.int32), {"long_name": "mission step"}),
            "x": ("x", x, {"standard_name": "projection_x_coordinate", "units": "m"}),
            "y": ("y", y, {"standard_name": "projection_y_coordinate", "units": "m"}),
        },
        attrs={"Conventions": "CF-1.8", "title": "aslap belief per step", "source": "aslap"},
    )
    ds["crs"] = ((), np.int32(0), cf)
    atomic_write(path, lambda p: ds.to_netcdf(p, engine="scipy", format="NETCDF3_64BIT"))


def physical_history(world, h: dict[str, Array]) -> dict[str, tuple[Array, Array]]:
    """The belief per step (normalised ``mean``, ``var`` of φ̂ (T, n), ``zmean``,
    ``zvar`` (T, S, n)) as :func:`write_netcdf` takes it, in physical units."""
    sc = world.scalers
    out = {
        world.latent: (
            sc[world.latent].inverse(h["mean"]),
            sc[world.latent].inverse_variance(h["var"]),
        )
    }
    for s, name in enumerate(world.observables):
        out[name] = (sc[name].inverse(h["zmean"][:, s]), sc[name].inverse_variance(h["zvar"][:, s]))
    return out


def write_mission_maps(folder: Path, world, result) -> list[Path]:
    """Every map of one simulated mission (``result`` run with ``record=True``) under
    ``folder``: the final belief's rasters, the tracks, the readings, and belief.nc."""
    if result.history is None:
        raise ValueError("the mission was run without record=True")
    folder.mkdir(parents=True, exist_ok=True)
    clear_temporaries(folder)  # left by an earlier write killed part way
    g, crs, h = world.grid, world.survey.crs, result.history
    sc = world.scalers
    layers = [
        Layer(
            world.latent,
            sc[world.latent].inverse(h["mean"][-1]),
            np.sqrt(sc[world.latent].inverse_variance(h["var"][-1])),
        )
    ] + [
        Layer(
            name,
            sc[name].inverse(h["zmean"][-1, s]),
            np.sqrt(sc[name].inverse_variance(h["zvar"][-1, s])),
        )
        for s, name in enumerate(world.observables)
    ]
    paths = write_rasters(folder, g, crs, layers)
    names = [world.observables[k] for k in result.sensors]
    write_geojson(folder / "tracks.geojson", tracks_geojson(g, crs, result.paths, names))
    T1, N = result.paths.shape
    cells = result.paths.reshape(-1)
    robots = np.tile(np.arange(N), T1)
    steps = np.repeat(np.arange(T1), N)
    values = [
        float(sc[names[r]].inverse(v))
        for r, v in zip(robots, result.readings.reshape(-1), strict=True)
    ]
    props = [
        {"robot": int(r), "sensor": names[r], "value": v, "step": int(t), "time": float(t)}
        for r, v, t in zip(robots, values, steps, strict=True)
    ]
    write_geojson(folder / "samples.geojson", samples_geojson(crs, g.centres[cells], props))
    history = physical_history(world, h)
    truth = {world.latent: sc[world.latent].inverse(world.latent_truth)} | {
        name: sc[name].inverse(world.truth[:, s]) for s, name in enumerate(world.observables)
    }
    robots = (g.centres[result.paths], names)
    write_netcdf(folder / "belief.nc", g, crs, np.arange(T1), history, truth, robots)
    return [*paths, folder / "tracks.geojson", folder / "samples.geojson", folder / "belief.nc"]


def write_session_maps(folder: Path, session) -> None:
    """A field session's maps under ``folder``: the current belief's rasters, each
    robot's track through its fixes (from its start), every reading, and belief.nc over
    the steps planned so far."""
    folder.mkdir(parents=True, exist_ok=True)
    model, world = session.model, session.model.world
    g, crs, sc = world.grid, world.survey.crs, world.scalers
    zmean, zvar = session.belief.zmean()[0], session.belief.zvar()[0]
    lmean, lsd = session.latent()
    layers = [Layer(world.latent, lmean, lsd)] + [
        Layer(name, sc[name].inverse(zmean[s]), np.sqrt(sc[name].inverse_variance(zvar[s])))
        for s, name in enumerate(world.observables)
    ]
    write_rasters(folder, g, crs, layers)
    log = session.log
    names = [session.robot_sensor(r) for r in range(session.team.n_robots)]
    slat, slon = model.cell_degrees(session.start_cells)
    feats = []
    for r, name in enumerate(names):
        mine = log[log["robot"] == r].sort_values("time", kind="stable")
        lon = np.r_[slon[r], mine["lon"].to_numpy()]
        lat = np.r_[slat[r], mine["lat"].to_numpy()]
        coords = np.c_[lon, lat] if len(lon) > 1 else np.c_[[lon[0]] * 2, [lat[0]] * 2]
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": coords.tolist()},
                "properties": {"robot": r, "sensor": name},
            }
        )
    write_geojson(folder / "tracks.geojson", {"type": "FeatureCollection", "features": feats})
    points = [
        {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": [float(row.lon), float(row.lat)]},
            "properties": {
                "robot": int(row.robot),
                "sensor": names[int(row.robot)],
                "value": float(row.value),
                "step": int(row.step),
                "time": float(row.time),
            },
        }
        for row in log.itertuples()
    ]
    write_geojson(folder / "samples.geojson", {"type": "FeatureCollection", "features": points})
    if session.history:
        h = session.latent_history()
        steps = h["steps"]
    else:  # nothing planned yet: the prior
        now = session.belief.latent().everywhere()
        h = {"zmean": zmean[None], "zvar": zvar[None], "mean": now.mean, "var": now.var}
        steps = np.array([0])
    history = physical_history(world, h)
    write_netcdf(folder / "belief.nc", g, crs, steps, history)


MAP_TRIAL_KEY = 0x3A95  # the representative trial's draw, apart from every other stream


def write_experiment_maps(folder: Path, world, config) -> dict:
    """Maps of one representative trial of an experiment setting, each condition under
    ``folder/<condition>/``: the trial is drawn from the setting's seed (and recorded in
    what this returns, for summary.json), then run again with its starts, noise and
    planner streams, as the experiment ran it."""
    import dataclasses

    from aslap.sim.experiment import plan_rng, trial_rng, trial_starts
    from aslap.sim.mission import run_mission, team_sensors

    seed = config.scenario.seed
    trial = int(np.random.default_rng([seed, MAP_TRIAL_KEY]).integers(config.trials))
    N = len(team_sensors(world.n_sensors, config.mission.robots_per_sensor))
    starts = trial_starts(world.grid.n_cells, N, config.trials, seed)[trial]
    for cond in config.conditions:
        cfg = dataclasses.replace(config.mission, correlation=cond == "correlation")
        result = run_mission(
            world, cfg, starts, trial_rng(seed, trial), plan_rng(seed, trial), record=True
        )
        write_mission_maps(folder / cond, world, result)
    return {"trial": trial, "conditions": list(config.conditions), "folder": str(folder)}

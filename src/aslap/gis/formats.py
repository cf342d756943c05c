"""Results as GIS tools open them: GeoTIFF rasters, GeoJSON vectors, CF NetCDF.

DESIGN.md's conventions: rasters are Cloud-Optimized GeoTIFFs in the world's CRS (UTM
for surveys) with nodata outside the water and band descriptions and units set, one
mean and one sd raster per quantity, in physical units; vectors are RFC 7946 GeoJSON
(WGS 84, [lon, lat]): one LineString per robot (``tracks.geojson``) and one Point per
reading (``samples.geojson``); the belief over steps goes to ``belief.nc`` (CF-1.8,
the CRS as a grid mapping). rasterio (its wheels carry GDAL) writes the rasters, xarray
the NetCDF.

Quantities keep the names people gave them (``Temp °C``, ``O₂ %``) inside every file: a
band's description and ``quantity`` tag, a variable's ``long_name`` and ``quantity``
attribute, ``robot_sensor`` (UTF-8 characters), the GeoJSON properties. File and variable
names are slugs of them (:mod:`aslap.names`): ``temp-c-mean.tif``, ``temp_c_mean``.

The grid's row 0 is its southern row; a raster's row 0 is its northern one, so rows are
flipped on the way out.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pyproj import CRS, Transformer

from aslap.io import atomic_write, write_json
from aslap.names import slugs, variable_stems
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
    """The unit of a quantity by its name (any text), ``units of <name>`` if unknown."""
    return UNITS.get(str(name).lower(), f"units of {name}")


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


def write_geotiff(
    path: Path,
    grid: Grid,
    crs: str,
    values: Array,
    description: str,
    unit: str,
    tags: dict[str, str] | None = None,
):
    """One band, float64, NaN nodata, as a Cloud-Optimized GeoTIFF (written to a
    temporary file and renamed into place); ``description``, ``unit`` and the band's
    ``tags`` are any text (GDAL stores UTF-8)."""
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
                if tags:
                    dst.update_tags(1, **tags)

        atomic_write(path, write)


def _cog_profile(src) -> dict:
    profile = dict(src.profile)
    profile.update(driver="COG", compress="deflate", predictor=3, blocksize=256)
    for key in ("blockxsize", "blockysize", "tiled", "interleave"):
        profile.pop(key, None)
    return profile


def write_rasters(folder: Path, grid: Grid, crs: str, layers: list[Layer]) -> list[Path]:
    """``<slug>-mean.tif`` and ``<slug>-sd.tif`` for each layer (:func:`aslap.names.slugs`
    of the layers' names); the true name is the band's description (``Temp °C mean``)
    and its ``quantity`` tag."""
    out = []
    slug = slugs(layer.name for layer in layers)
    for layer in layers:
        unit = units_of(layer.name)
        for what, values in (("mean", layer.mean), ("sd", layer.sd)):
            path = folder / f"{slug[layer.name]}-{what}.tif"
            stat = "mean" if what == "mean" else "standard deviation"
            tags = {"quantity": layer.name, "statistic": stat}
            write_geotiff(path, grid, crs, values, f"{layer.name} {stat}", unit, tags)
            out.append(path)
    return out


def to_lonlat(crs: str, xy: Array) -> Array:
    tf = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    lon, lat = tf.transform(xy[:, 0], xy[:, 1])
    return np.c_[lon, lat]


def tracks_geojson(grid: Grid, crs: str, paths: NDArray[np.int64], sensors: list[str]) -> dict:
    """One LineString per robot through its cells' centres (paths (T+1, N))."""
    feats = []
    for r in range(paths.shape[1]):
        coords = to_lonlat(crs, grid.centres[paths[:, r]])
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
    coords = to_lonlat(crs, xy)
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
    """GeoJSON on one line (:func:`aslap.io.write_json`)."""
    write_json(path, doc, indent=None)


def load_writers() -> None:
    """Load what the first GeoTIFF and netCDF writes load, by writing a one-cell file of
    each into a scratch folder: rasterio and GDAL's driver, and xarray, whose netCDF
    writer looks up dask's scheduler and so imports dask.distributed where it is
    installed (seconds on a loaded machine). For a caller that must not stall at its
    first write (``aslap fly`` runs it in a thread beside its loop)."""
    import tempfile

    import rasterio
    import xarray as xr

    with tempfile.TemporaryDirectory() as scratch:
        xr.Dataset({"v": ("x", np.zeros(1))}).to_netcdf(Path(scratch) / "w.nc")
        profile = {"driver": "GTiff", "height": 1, "width": 1, "count": 1, "dtype": "float64"}
        profile |= {"crs": "EPSG:4326", "transform": rasterio.Affine(1.0, 0.0, 0.0, 0.0, -1.0, 1.0)}
        with rasterio.open(Path(scratch) / "w.tif", "w", **profile) as dst:
            dst.write(np.zeros((1, 1)), 1)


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
    ``<stem>_mean`` and ``<stem>_var`` over (step, y, x) with the CRS as grid mapping,
    where the stem is the name's :func:`aslap.names.variable_stems` (CF's variable
    names) and the true name is each variable's ``quantity`` attribute and begins its
    ``long_name``.

    A simulated mission also knows ``truth`` (name → (n,), written as ``<stem>_truth``
    over (y, x)) and where its robots were: ``robots`` = (positions (T, N, 2) in the
    CRS's metres, each robot's sensor), written as ``robot_x`` and ``robot_y`` over
    (step, robot) with ``robot_sensor`` (the sensors' true names, as UTF-8 characters)
    over (robot)."""
    import xarray as xr

    x, y = grid.axes()
    y = y[::-1]  # north first
    cf = CRS.from_user_input(crs).to_cf()
    stem = variable_stems([*history, *(truth or {})])
    data = {}
    for name, (mean, var) in history.items():
        unit = units_of(name)
        for what, values, u in (("mean", mean, unit), ("var", var, f"({unit})^2")):
            cube = np.stack([to_raster(grid, v) for v in np.asarray(values)])
            stat = "mean" if what == "mean" else "variance"
            data[f"{stem[name]}_{what}"] = (
                ("step", "y", "x"),
                cube,
                {
                    "long_name": f"{name} {stat}",
                    "quantity": name,
                    "statistic": stat,
                    "units": u,
                    "grid_mapping": "crs",
                },
            )
    for name, values in (truth or {}).items():
        data[f"{stem[name]}_truth"] = (
            ("y", "x"),
            to_raster(grid, np.asarray(values, dtype=np.float64)),
            {
                "long_name": f"{name} truth",
                "quantity": name,
                "statistic": "truth",
                "units": units_of(name),
                "grid_mapping": "crs",
            },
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
        # Unicode, not bytes: xarray writes it as UTF-8 characters (``_Encoding``).
        data["robot_sensor"] = (
            ("robot",),
            np.array([str(s) for s in sensors], dtype=np.str_),
            {"long_name": "sensor of each robot"},
        )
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

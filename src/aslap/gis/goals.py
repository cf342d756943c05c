"""A goal's maps of a belief (``--goal``, :mod:`aslap.planning.goals`): a level set's p
raster (``p-below-<VALUE>.tif``) and ``regions.geojson`` (confidently in, confidently
out, uncertain: unions of whole cells); an extreme's ``extreme.geojson`` (its estimated
place, the 90 % credible region of where it is, the value's interval) and
``p-extreme.tif`` (the argmax distribution, from joint draws of the belief,
:mod:`aslap.sim.extreme`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import shapely
from numpy.typing import NDArray
from pyproj import Transformer

from aslap.gis.formats import to_lonlat, units_of, write_geojson, write_geotiff
from aslap.planning.goals import REGIONS, Goal, region_cells, region_names
from aslap.world.grid import Grid
from aslap.world.metrics import CONFIDENT

Array = NDArray[np.float64]


def value_token(value: float) -> str:
    """A goal's VALUE as a file-name part: Python's shortest round-trip text of the number
    (``134.2225``; a whole number without ``.0``), ``-`` written ``m`` and an exponent's
    ``+`` dropped, so only ``[0-9.em]`` remain: ``-0.6246`` → ``m0.6246``, ``1e-05`` →
    ``1em05``, ``1e+20`` → ``1e20``. Two distinct VALUEs never share a token."""
    text = repr(float(value))
    if text.endswith(".0"):
        text = text[:-2]
    return text.replace("+", "").replace("-", "m")


def goal_raster_name(goal: Goal) -> str:
    """The level set's p raster: ``p-below-<VALUE>.tif`` or ``p-above-<VALUE>.tif``
    (:func:`value_token`); only the VALUE, never the latent's name, goes into it."""
    return f"p-{goal.event}-{value_token(goal.value)}.tif"


def cells_polygon(grid: Grid, cells: NDArray[np.bool_]) -> shapely.Geometry:
    """The union of the water cells where ``cells`` (n,) holds, in the grid's CRS: a
    Polygon or MultiPolygon (cells that touch only at a corner are separate parts),
    with holes where other cells lie inside; empty if no cell holds. The squares share
    their edges exactly (one array of edge coordinates), so their union is a valid
    coverage union and its area is the cells' count times a cell's area; collinear
    vertices along straight runs of cells are removed."""
    cells = np.asarray(cells, dtype=bool)
    if cells.shape != (grid.n_cells,):
        raise ValueError(f"expected cells of shape ({grid.n_cells},), got {cells.shape}")
    rows, cols = grid.shape
    xs = grid.origin[0] + np.arange(cols + 1) * grid.cell[0]
    ys = grid.origin[1] + np.arange(rows + 1) * grid.cell[1]
    r, c = grid.rowcol[cells, 0], grid.rowcol[cells, 1]
    if not len(r):
        return shapely.Polygon()
    boxes = shapely.box(xs[c], ys[r], xs[c + 1], ys[r + 1])
    return shapely.simplify(shapely.coverage_union_all(boxes), 0.0)


def lonlat_geometry(crs: str, geom: shapely.Geometry) -> dict | None:
    """A geometry in ``crs`` metres as an RFC 7946 GeoJSON geometry in WGS 84 [lon, lat]
    (exteriors counter-clockwise, holes clockwise); None (GeoJSON's null geometry) if
    it is empty. Vertices are projected one by one: a cell's straight edges in the
    projected CRS are straight in lon/lat to well under a millimetre at a lake's scale."""
    if geom.is_empty:
        return None
    tf = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    out = shapely.transform(geom, lambda xy: np.c_[tf.transform(xy[:, 0], xy[:, 1])])
    return json.loads(shapely.to_geojson(shapely.orient_polygons(out, exterior_cw=False)))


def level_set_regions(world, goal: Goal, p: Array) -> list[dict]:
    """A level set's regions for p (n,), in :data:`~aslap.planning.goals.REGIONS`'
    order: each a dict with ``kind`` (in / out / uncertain), ``region`` (what a water
    manager calls it: ``below 134.2225``, ``above 134.2225``, ``uncertain``), ``p`` (the
    range of p it covers), ``cells``, ``area_m2`` (its polygon's area in the world's
    projected CRS: the cells times a cell's area, as
    :func:`~aslap.planning.goals.region_areas`), and ``geometry`` (its
    :func:`cells_polygon`, projected metres)."""
    p = np.asarray(p, dtype=np.float64)
    if p.shape != (world.grid.n_cells,):
        raise ValueError(f"expected p of shape ({world.grid.n_cells},), got {p.shape}")
    names, masks = region_names(goal), region_cells(p)
    bounds = {
        "in": [CONFIDENT, 1.0],
        "out": [0.0, 1.0 - CONFIDENT],
        "uncertain": [1.0 - CONFIDENT, CONFIDENT],
    }
    out = []
    for kind in REGIONS:
        geom = cells_polygon(world.grid, masks[kind])
        out.append(
            {
                "kind": kind,
                "region": names[kind],
                "p": bounds[kind],
                "cells": int(masks[kind].sum()),
                "area_m2": float(geom.area),
                "geometry": geom,
            }
        )
    return out


def regions_geojson(world, goal: Goal, p: Array) -> dict:
    """``regions.geojson``: one Feature per region of :func:`level_set_regions` (a
    (Multi)Polygon in WGS 84, or a null geometry where the region has no cell), with
    properties ``region``, ``kind``, ``area_m2``, ``cells``, ``p`` ([low, high] of p
    there; the ends at 0.05 and 0.95 belong to the confident regions), ``goal`` (its
    text, ``below:134.2225``), ``quantity`` (the latent's name) and ``units``."""
    crs = world.survey.crs
    props = {"goal": goal.text, "quantity": world.latent, "units": units_of(world.latent)}
    return {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "geometry": lonlat_geometry(crs, r["geometry"]),
                "properties": {k: v for k, v in r.items() if k != "geometry"} | props,
            }
            for r in level_set_regions(world, goal, p)
        ],
    }


def goal_estimate(world, goal: Goal, mean: Array, var: Array, extreme: dict | None = None) -> dict:
    """What a goal's maps say, as mission.json records it, for φ̂'s normalised ``mean``
    and ``var`` (n,) of one mission.

    A level set: ``goal``, ``raster`` (its p file's name) and ``regions``, kind (in /
    out / uncertain) → {``region``, ``cells``, ``area_m2``}.

    An extreme: ``goal`` and ``location``, the cell where the mean is highest (``max``)
    or lowest (``min``), as the metrics place it: ``cell``, ``xy_m``, ``lon_lat``, and
    ``mean`` and ``sd`` there (physical units). With ``extreme``
    (:func:`~aslap.belief.extreme.extreme_summary`), also ``location.probability`` (of
    the extreme being at that cell), ``credible_region`` {``mass`` (asked for, 0.9),
    ``region_mass`` (held), ``cells`` (indices, most probable first), ``area_m2``,
    ``contains_location``}, ``value`` {``low``, ``median``, ``high``, ``mass``,
    ``units``} (the extreme's value: quantiles (1 ∓ mass)/2 and ½ of the draws'),
    ``mode`` {``cell``, ``xy_m``, ``probability``}, ``entropy_nats``, ``draws`` and
    ``joint`` (whether the draws were joint, :func:`mission_extreme`)."""
    mean, var = _checked_moments(world, mean, var)
    if goal.is_level:
        p = goal.probability(world, mean[None], var[None])[0]
        regions = {
            r["kind"]: {k: r[k] for k in ("region", "cells", "area_m2")}
            for r in level_set_regions(world, goal, p)
        }
        return {"goal": goal.text, "raster": goal_raster_name(goal), "regions": regions}
    if not goal.is_extreme:
        raise ValueError("the map goal has no goal outputs")
    sc = world.scalers[world.latent]
    cell = int(np.argmax(mean) if goal.upper else np.argmin(mean))
    xy = world.grid.centres[cell]
    location = {
        "cell": cell,
        "xy_m": xy.tolist(),
        "lon_lat": to_lonlat(world.survey.crs, xy[None])[0].tolist(),
        "mean": float(sc.inverse(mean[cell])),
        "sd": float(np.sqrt(sc.inverse_variance(var[cell]))),
    }
    out = {"goal": goal.text, "location": location}
    if extreme is None:
        return out
    p = np.asarray(extreme["probability"], dtype=np.float64)
    region = np.asarray(extreme["region"], dtype=np.int64)
    mode = int(extreme["mode_cell"])
    location["probability"] = float(p[cell])
    return out | {
        "credible_region": {
            "mass": float(extreme["mass"]),
            "region_mass": float(extreme["region_mass"]),
            "cells": region.tolist(),
            "area_m2": float(extreme["region_area_m2"]),
            "contains_location": bool(np.isin(cell, region)),
        },
        "value": {
            "low": float(extreme["value_low"]),
            "median": float(extreme["value_median"]),
            "high": float(extreme["value_high"]),
            "mass": float(extreme["mass"]),
            "units": units_of(world.latent),
        },
        "mode": {
            "cell": mode,
            "xy_m": world.grid.centres[mode].tolist(),
            "probability": float(extreme["mode_probability"]),
        },
        "entropy_nats": float(extreme["entropy"]),
        "draws": int(extreme["draws"]),
        "joint": bool(extreme.get("joint", True)),
    }


def extreme_geojson(world, goal: Goal, mean: Array, var: Array, extreme: dict | None) -> dict:
    """``extreme.geojson`` for a ``max`` or ``min`` goal (:func:`goal_estimate`'s
    figures), in WGS 84: a Point ``location`` (the mean's extreme: properties ``cell``,
    ``mean``, ``sd``, and with ``extreme`` its ``probability`` and the value's
    ``value_low``, ``value_median``, ``value_high`` and ``mass``); with ``extreme`` also
    the ``credible_region``, the union of its cells ((Multi)Polygon; ``mass``,
    ``region_mass``, ``cells``, ``area_m2`` in the projected CRS, ``contains_location``)
    and a Point ``mode`` (the most probable cell; ``cell``, ``probability``). Every
    feature's properties name it (``feature``) and carry ``goal``, ``quantity`` and
    ``units``."""
    est = goal_estimate(world, goal, mean, var, extreme)
    crs, g = world.survey.crs, world.grid
    common = {"goal": goal.text, "quantity": world.latent, "units": units_of(world.latent)}
    loc = est["location"]
    props = {k: loc[k] for k in ("cell", "mean", "sd")} | (
        {"probability": loc["probability"]}
        | {f"value_{k}": est["value"][k] for k in ("low", "median", "high")}
        | {"mass": est["value"]["mass"], "joint": est["joint"]}
        if extreme is not None
        else {}
    )
    feats = [_point(crs, g.centres[loc["cell"]], {"feature": "location"} | props | common)]
    if extreme is not None:
        region = est["credible_region"]
        cells = np.zeros(g.n_cells, dtype=bool)
        cells[region["cells"]] = True
        geom = cells_polygon(g, cells)
        feats.append(
            {
                "type": "Feature",
                "geometry": lonlat_geometry(crs, geom),
                "properties": {"feature": "credible_region"}
                | {k: v for k, v in region.items() if k != "cells"}
                | {"cells": len(region["cells"]), "area_m2": float(geom.area)}
                | common,
            }
        )
        mode = est["mode"]
        props = {"feature": "mode", "cell": mode["cell"], "probability": mode["probability"]}
        feats.append(_point(crs, g.centres[mode["cell"]], props | common))
    return {"type": "FeatureCollection", "features": feats}


def _point(crs: str, xy: Array, props: dict) -> dict:
    lonlat = to_lonlat(crs, np.asarray(xy, dtype=np.float64)[None])[0]
    return {
        "type": "Feature",
        "geometry": {"type": "Point", "coordinates": lonlat.tolist()},
        "properties": props,
    }


def _checked_moments(world, mean: Array, var: Array) -> tuple[Array, Array]:
    n = world.grid.n_cells
    mean, var = np.asarray(mean, dtype=np.float64), np.asarray(var, dtype=np.float64)
    if mean.shape != (n,) or var.shape != (n,):
        raise ValueError(f"mean and var must have shape ({n},), got {mean.shape}, {var.shape}")
    return mean, var


def write_goal_outputs(
    folder: Path, world, goal: Goal, mean: Array, var: Array, extreme: dict | None = None
) -> list[Path]:
    """A goal's maps of one mission under ``folder``, from φ̂'s normalised ``mean`` and
    ``var`` (n,); nothing for the map goal. Returns the paths written.

    - A level set: ``p-below-<VALUE>.tif`` (or ``p-above-…``; :func:`goal_raster_name`),
      p at every water cell (NaN nodata off the water), a COG like the belief's rasters,
      its band's tags ``quantity`` (the latent), ``statistic`` (``probability``),
      ``goal``, ``event`` and ``value``; and ``regions.geojson``
      (:func:`regions_geojson`).
    - An extreme: ``extreme.geojson`` (:func:`extreme_geojson`) and, with ``extreme``
      (:func:`~aslap.belief.extreme.extreme_summary` of joint draws, e.g.
      :func:`mission_extreme`), ``p-extreme.tif``: the probability that each cell holds
      the latent's maximum (or minimum), its argmax distribution.

    The water is the grid's water cells, as the rasters show it: the regions are unions
    of whole cells, not clipped to the surveyed outline, so their areas add up to the
    cells' count times a cell's area (:func:`~aslap.planning.goals.region_areas`).
    """
    if goal.is_map:
        return []
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    mean, var = _checked_moments(world, mean, var)
    g, crs, latent = world.grid, world.survey.crs, world.latent
    tags = {"quantity": latent, "statistic": "probability", "goal": goal.text}
    if goal.is_level:
        p = goal.probability(world, mean[None], var[None])[0]
        path = folder / goal_raster_name(goal)
        sign = "<" if goal.event == "below" else ">"
        tags |= {"event": goal.event, "value": repr(goal.value)}
        write_geotiff(path, g, crs, p, f"P({latent} {sign} {goal.value:g})", "1", tags)
        write_geojson(folder / "regions.geojson", regions_geojson(world, goal, p))
        return [path, folder / "regions.geojson"]
    write_geojson(folder / "extreme.geojson", extreme_geojson(world, goal, mean, var, extreme))
    out = [folder / "extreme.geojson"]
    if extreme is not None:
        argmax = np.asarray(extreme["probability"], dtype=np.float64)
        path = folder / "p-extreme.tif"
        what = "maximum" if goal.upper else "minimum"
        write_geotiff(path, g, crs, argmax, f"P(the {what} of {latent} is here)", "1", tags)
        out.append(path)
    return out


def describe_estimate(est: dict) -> str:
    """A :func:`goal_estimate` in words, one line: a level set's areas, or where an
    extreme is (cell, latitude, longitude) with its value's interval and credible
    region."""
    if "regions" in est:
        return ", ".join(
            f"{r['region']} {float(r['area_m2']):.0f} m² ({r['cells']} cells)"
            for r in est["regions"].values()
        )
    loc = est["location"]
    lon, lat = loc["lon_lat"]
    text = (
        f"at cell {loc['cell']} ({float(lat):.6f}, {float(lon):.6f}), mean {float(loc['mean']):.4g}"
    )
    if "value" in est:
        v, region = est["value"], est["credible_region"]
        text += (
            f"; {float(v['mass']):.0%} interval of the {est['goal']} {float(v['low']):.4g} to "
            f"{float(v['high']):.4g} {v.get('units', '')}".rstrip()
            + f", {float(region['mass']):.0%} credible region {len(region['cells'])} cells "
            f"({float(region['area_m2']):.0f} m²)"
        )
    return text

"""A goal's maps (issue 27): the p raster is p cell by cell, the regions are the unions
of their cells with the areas region_areas gives, a hand-made p gives the polygons
drawn by hand, and an extreme's outputs outline a credible region around its estimate."""

import json
import re

import numpy as np
import pytest
import rasterio
import shapely
from pyproj import Transformer

from aslap.config import MissionConfig
from aslap.gis import cells_polygon, goal_raster_name, value_token, write_goal_outputs
from aslap.planning.goals import Goal, region_areas
from aslap.sim.extreme import mission_extreme, replayed_belief
from aslap.sim.mission import run_mission
from aslap.sim.streams import trial_rng


def _cell_values(path, grid):
    """A raster's value at every water cell (n,), and whether it is NaN off the water."""
    with rasterio.open(path) as src:
        img = src.read(1)
        layout, tags = src.tags(ns="IMAGE_STRUCTURE")["LAYOUT"], src.tags(1)
    rr = grid.shape[0] - 1 - grid.rowcol[:, 0]
    assert layout == "COG"
    assert np.array_equal(~np.isnan(img), grid.water[::-1])
    return img[rr, grid.rowcol[:, 1]], tags


def _to_metres(world, geometry: dict):
    """A GeoJSON geometry (WGS 84) back in the world's CRS."""
    tf = Transformer.from_crs("EPSG:4326", world.survey.crs, always_xy=True)
    geom = shapely.from_geojson(json.dumps(geometry))
    return shapely.transform(geom, lambda xy: np.c_[tf.transform(xy[:, 0], xy[:, 1])])


@pytest.mark.parametrize(
    ("value", "token"),
    [
        (134.2225, "134.2225"),
        (-0.6246, "m0.6246"),
        (140.0, "140"),
        (1e-05, "1em05"),
        (1e20, "1e20"),
    ],
)
def test_a_value_becomes_a_plain_file_name(value, token):
    """VALUE_TOKEN: only [0-9.em] in the name, one token per number."""
    assert value_token(value) == token
    name = goal_raster_name(Goal("below", value))
    assert name == f"p-below-{token}.tif" and re.fullmatch(r"p-below-[0-9.em]+\.tif", name)
    assert goal_raster_name(Goal("above", value)) == f"p-above-{token}.tif"


def test_the_p_raster_is_p_at_every_water_cell(synthetic_world, tmp_path):
    """P_RASTER: cell by cell P(φ < τ) of φ̂'s mean and variance, NaN off the water."""
    world = synthetic_world
    rng = np.random.default_rng(7)
    n = world.grid.n_cells
    mean, var = world.latent_truth + rng.normal(0, 0.1, n), rng.uniform(0.001, 0.05, n)
    goal = Goal.parse("below:0.3437")
    paths = write_goal_outputs(tmp_path, world, goal, mean, var)
    assert [p.name for p in paths] == ["p-below-0.3437.tif", "regions.geojson"]
    got, tags = _cell_values(tmp_path / "p-below-0.3437.tif", world.grid)
    from scipy.stats import norm

    tau = world.scalers["phi"].transform(0.3437)
    np.testing.assert_allclose(got, norm.cdf((tau - mean) / np.sqrt(var)), rtol=1e-12, atol=1e-15)
    assert tags["goal"] == "below:0.3437" and tags["quantity"] == "phi"
    assert tags["statistic"] == "probability" and tags["event"] == "below"


def test_the_regions_cover_the_water_with_the_areas_of_region_areas(synthetic_world, tmp_path):
    """REGIONS_AREAS: in + out + uncertain = the water cells × a cell's area."""
    world = synthetic_world
    n = world.grid.n_cells
    mean = world.latent_truth
    var = np.full(n, 0.02)
    goal = Goal.parse("above:0.3437")
    write_goal_outputs(tmp_path, world, goal, mean, var)
    doc = json.loads((tmp_path / "regions.geojson").read_text())
    feats = {f["properties"]["kind"]: f for f in doc["features"]}
    assert list(feats) == ["in", "out", "uncertain"]
    p = goal.probability(world, mean[None], var[None])[0]
    want = region_areas(world, p)
    dx, dy = world.grid.cell
    assert sum(f["properties"]["cells"] for f in feats.values()) == n
    total = sum(f["properties"]["area_m2"] for f in feats.values())
    assert total == pytest.approx(n * dx * dy, rel=1e-12)
    for kind, f in feats.items():
        props = f["properties"]
        assert props["area_m2"] == pytest.approx(want[kind], rel=1e-12)
        assert props["goal"] == "above:0.3437" and props["quantity"] == "phi"
        assert props["region"] == {"in": "above 0.3437", "out": "below 0.3437"}.get(
            kind, "uncertain"
        )
        if props["cells"]:  # back in metres, the polygon's area is the cells' again
            assert _to_metres(world, f["geometry"]).area == pytest.approx(want[kind], rel=1e-6)
        else:
            assert f["geometry"] is None and props["area_m2"] == 0.0


def test_a_hand_made_p_gives_the_halves_drawn_by_hand(synthetic_world, tmp_path):
    """HALVES: p = 1 on the western columns and 0 on the eastern ones: the set is the
    western water cells, its complement the eastern ones, nothing uncertain."""
    world = synthetic_world
    g = world.grid
    west = g.rowcol[:, 1] < g.shape[1] // 2
    tau = float(world.scalers["phi"].transform(0.0))
    mean = np.where(west, tau - 50.0, tau + 50.0)  # p = Φ(±50 / 0.1): 1 and 0
    write_goal_outputs(tmp_path, world, Goal("below", 0.0), mean, np.full(g.n_cells, 0.01))
    feats = {
        f["properties"]["kind"]: f
        for f in json.loads((tmp_path / "regions.geojson").read_text())["features"]
    }
    x0, y0 = g.origin
    dx, dy = g.cell

    def by_hand(mask):  # one square per cell, unioned
        r, c = g.rowcol[mask, 0], g.rowcol[mask, 1]
        return shapely.union_all(
            [
                shapely.box(x0 + j * dx, y0 + i * dy, x0 + (j + 1) * dx, y0 + (i + 1) * dy)
                for i, j in zip(r, c, strict=True)
            ]
        )

    for kind, mask in (("in", west), ("out", ~west)):
        want = by_hand(mask)
        assert cells_polygon(g, mask).equals(want)  # the same point set
        got = _to_metres(world, feats[kind]["geometry"])
        assert got.symmetric_difference(want).area < 1e-6 * want.area
        assert feats[kind]["properties"]["cells"] == int(mask.sum())
    # the halves meet along one straight line x = x0 + (cols // 2) dx
    line = cells_polygon(g, west).intersection(cells_polygon(g, ~west))
    xs = shapely.get_coordinates(line)[:, 0]
    np.testing.assert_allclose(xs, x0 + (g.shape[1] // 2) * dx, rtol=1e-12)
    assert feats["uncertain"]["geometry"] is None
    assert feats["uncertain"]["properties"] == feats["uncertain"]["properties"] | {
        "cells": 0,
        "area_m2": 0.0,
    }


def test_no_cell_makes_an_empty_polygon_and_a_wrong_shape_is_refused(synthetic_world):
    g = synthetic_world.grid
    assert cells_polygon(g, np.zeros(g.n_cells, dtype=bool)).is_empty
    with pytest.raises(ValueError, match=rf"\({g.n_cells},\)"):
        cells_polygon(g, np.zeros(g.n_cells + 1, dtype=bool))


@pytest.fixture(scope="module")
def max_mission(synthetic_world):
    world = synthetic_world
    cfg = MissionConfig(horizon=8, goal="max")
    starts = np.full(2, world.grid.center_cell())
    return cfg, run_mission(world, cfg, starts, trial_rng(3, 0), record=True)


def test_the_replayed_belief_is_the_missions_own(synthetic_world, max_mission):
    """REPLAY: the recorded readings, given again, give the mission's Ẑ and φ̂."""
    cfg, result = max_mission
    belief = replayed_belief(synthetic_world, cfg, result)
    h = result.history
    np.testing.assert_allclose(belief.zmean()[0], h["zmean"][-1], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(belief.zvar()[0], h["zvar"][-1], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(belief.mapped().mean[0], h["mean"][-1], rtol=1e-10, atol=1e-12)


def test_an_extremes_outputs_outline_a_credible_region_round_its_estimate(
    synthetic_world, max_mission, tmp_path
):
    """EXTREME: the location is the mean's argmax, inside the 90 % credible region;
    p-extreme.tif is the argmax distribution; the value's interval is ordered."""
    world = synthetic_world
    cfg, result = max_mission
    goal = Goal.of(cfg)
    extreme = mission_extreme(world, cfg, result, goal, seed=3)
    assert extreme["joint"]
    mean, var = result.history["mean"][-1], result.history["var"][-1]
    paths = write_goal_outputs(tmp_path, world, goal, mean, var, extreme)
    assert [p.name for p in paths] == ["extreme.geojson", "p-extreme.tif"]
    p, tags = _cell_values(tmp_path / "p-extreme.tif", world.grid)
    np.testing.assert_array_equal(p, extreme["probability"])
    assert p.sum() == pytest.approx(1.0) and tags["goal"] == "max"
    feats = {
        f["properties"]["feature"]: f
        for f in json.loads((tmp_path / "extreme.geojson").read_text())["features"]
    }
    assert list(feats) == ["location", "credible_region", "mode"]
    loc, region = feats["location"], feats["credible_region"]
    cell = int(np.argmax(mean))
    assert loc["properties"]["cell"] == cell
    here = _to_metres(world, loc["geometry"])
    np.testing.assert_allclose(
        shapely.get_coordinates(here)[0], world.grid.centres[cell], atol=1e-6
    )
    outline = _to_metres(world, region["geometry"])
    assert outline.contains(here) and region["properties"]["contains_location"]
    assert region["properties"]["region_mass"] >= 0.9 - 1e-12
    assert region["properties"]["cells"] == len(extreme["region"])
    dx, dy = world.grid.cell
    assert outline.area == pytest.approx(len(extreme["region"]) * dx * dy, rel=1e-6)
    props = loc["properties"]
    assert props["value_low"] <= props["value_median"] <= props["value_high"]
    assert props["probability"] == pytest.approx(extreme["probability"][cell])
    assert feats["mode"]["properties"]["cell"] == int(np.argmax(extreme["probability"]))


def test_an_extreme_without_draws_writes_only_its_location(synthetic_world, max_mission, tmp_path):
    world = synthetic_world
    cfg, result = max_mission
    h = result.history
    paths = write_goal_outputs(tmp_path, world, Goal("min"), h["mean"][-1], h["var"][-1])
    assert [p.name for p in paths] == ["extreme.geojson"]
    feats = json.loads((tmp_path / "extreme.geojson").read_text())["features"]
    assert [f["properties"]["feature"] for f in feats] == ["location"]
    assert feats[0]["properties"]["cell"] == int(np.argmin(h["mean"][-1]))


def test_the_map_goal_writes_nothing(synthetic_world, tmp_path):
    n = synthetic_world.grid.n_cells
    assert write_goal_outputs(tmp_path, synthetic_world, Goal(), np.zeros(n), np.ones(n)) == []
    assert list(tmp_path.iterdir()) == []

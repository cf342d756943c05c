import json

import numpy as np
import pandas as pd
import pytest
import shapely
from tests.conftest import FIELD_SCENARIO as SCENARIO

from aslap.errors import InputError
from aslap.field.model import Model
from aslap.field.replay import replay
from aslap.world.area import read_area


def _square(model, cx, cy, half):
    """[(lat, lon)] corners of a square in the model's metres."""
    x = np.array([cx - half, cx + half, cx + half, cx - half])
    y = np.array([cy - half, cy - half, cy + half, cy + half])
    lat, lon = model.to_degrees(x, y)
    return list(zip(lat.tolist(), lon.tolist(), strict=True))


@pytest.fixture(scope="module")
def area_files(tmp_path_factory, model):
    folder = tmp_path_factory.mktemp("areas")
    c = model.region.centroid
    outer = _square(model, c.x, c.y, 220.0)
    pier = _square(model, c.x + 40.0, c.y, 45.0)
    ring = lambda pts: [[lon, lat] for lat, lon in pts] + [[pts[0][1], pts[0][0]]]  # noqa: E731
    geo = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {},
                "geometry": {"type": "Polygon", "coordinates": [ring(outer), ring(pier)[::-1]]},
            }
        ],
    }
    (folder / "area.geojson").write_text(json.dumps(geo))
    plan = {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {"version": 2, "items": []},
        "geoFence": {
            "version": 2,
            "circles": [],
            "polygons": [
                {"inclusion": True, "version": 1, "polygon": [list(p) for p in outer]},
                {"inclusion": False, "version": 1, "polygon": [list(p) for p in pier]},
            ],
        },
        "rallyPoints": {"version": 2, "points": []},
    }
    (folder / "area.plan").write_text(json.dumps(plan))
    return folder


@pytest.fixture(scope="module")
def fenced(area_files):
    return Model.fit(SCENARIO, area=read_area(area_files / "area.plan"))


def test_geojson_holes_and_plan_exclusions_make_the_same_water(area_files, fenced):
    from_geojson = Model.fit(SCENARIO, area=read_area(area_files / "area.geojson"))
    np.testing.assert_array_equal(from_geojson.world.grid.water, fenced.world.grid.water)
    g = fenced.world.grid
    assert 0 < g.n_cells < g.water.size


def test_no_water_cell_touches_an_exclusion(fenced):
    g = fenced.world.grid
    x0 = g.origin[0] + g.rowcol[:, 1] * g.cell[0]
    y0 = g.origin[1] + g.rowcol[:, 0] * g.cell[1]
    boxes = shapely.box(x0, y0, x0 + g.cell[0], y0 + g.cell[1])
    assert not shapely.intersects(boxes, fenced.exclusions).any()
    assert shapely.contains_xy(fenced.region, g.centres[:, 0], g.centres[:, 1]).all()


def test_an_exclusion_polygon_is_never_entered(tmp_path, area_files, fenced):
    fenced.save(tmp_path / "model")
    g = fenced.world.grid
    # Start next to the pier on both sides.
    near = np.argsort(np.hypot(*(g.centres - np.array(fenced.exclusions.centroid.coords[0])).T))
    lat, lon = fenced.cell_degrees(near[:2])
    replay(
        tmp_path / "model",
        tmp_path / "s",
        team="z1:1,z2:1",
        starts=list(zip(lat, lon, strict=True)),
        steps=40,
        planner="lookahead",
    )
    log = pd.read_csv(tmp_path / "s" / "readings.csv")
    for _, track in log.groupby("robot"):
        x, y = fenced.to_metres(track["lat"].to_numpy(), track["lon"].to_numpy())
        assert not shapely.intersects_xy(fenced.exclusions, x, y).any()
        if len(x) > 1:
            line = shapely.LineString(np.c_[x, y])
            assert not line.intersects(fenced.exclusions)
            assert fenced.region.buffer(1e-6).contains(line)


@pytest.mark.parametrize(
    "doc, message",
    [
        ("not json", "not JSON"),
        (json.dumps([1, 2]), "expected a GeoJSON object"),
        (json.dumps({"foo": 1}), "neither GeoJSON"),
        (json.dumps({"type": "Point", "coordinates": [0, 0]}), "Point; expected a Polygon"),
        (json.dumps({"type": "Polygon", "coordinates": [[[0, 0], [1, 1]]]}), "at least 3"),
        (
            json.dumps({"type": "Polygon", "coordinates": [[[0, 0], [0, 100], [1, 1], [0, 0]]]}),
            "beyond ±180°/±90°",
        ),
        (
            json.dumps(
                {"type": "Polygon", "coordinates": [[[0, 0], [1, 1], [1, 0], [0, 1], [0, 0]]]}
            ),
            "crosses itself",
        ),
        (json.dumps({"fileType": "Plan", "mission": {}}), "no geoFence"),
        (
            json.dumps({"fileType": "Plan", "geoFence": {"polygons": [], "circles": []}}),
            "no inclusion polygon",
        ),
    ],
)
def test_bad_area_files(tmp_path, doc, message):
    path = tmp_path / "a.json"
    path.write_text(doc)
    with pytest.raises(InputError, match=message):
        read_area(path)


def test_an_area_away_from_the_survey_is_refused(tmp_path, model):
    pts = _square(model, 1e5, 1e5, 100.0)
    ring = [[lon, lat] for lat, lon in pts] + [[pts[0][1], pts[0][0]]]
    (tmp_path / "far.geojson").write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    with pytest.raises(InputError, match="no survey sample lies inside the area"):
        Model.fit(SCENARIO, area=read_area(tmp_path / "far.geojson"))


def test_plan_circles_cut_and_make_areas(tmp_path, model):
    c = model.region.centroid
    lat, lon = model.to_degrees(np.array([c.x]), np.array([c.y]))
    plan = {
        "fileType": "Plan",
        "geoFence": {
            "polygons": [],
            "circles": [
                {"inclusion": True, "circle": {"center": [lat[0], lon[0]], "radius": 200.0}},
                {"inclusion": False, "circle": {"center": [lat[0], lon[0]], "radius": 50.0}},
            ],
        },
    }
    (tmp_path / "c.plan").write_text(json.dumps(plan))
    region, cut = read_area(tmp_path / "c.plan").project(model.crs)
    assert region.area == pytest.approx(np.pi * (200.0**2 - 50.0**2), rel=1e-3)
    assert cut.contains(shapely.Point(c.x, c.y))

"""The survey area a crew draws: GeoJSON (RFC 7946) or a QGroundControl Plan's geofence.

Inclusion polygons (and circles) make the area; exclusion polygons (a pier, an island),
and the holes of GeoJSON polygons, are cut out of it. Coordinates are WGS 84 degrees;
:meth:`Area.project` puts them in the model's metric CRS.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from pyproj import Transformer
from shapely.geometry import Point, Polygon

from aslap.errors import InputError


@dataclass(frozen=True)
class Area:
    """Where the boats may go, in WGS 84 (x = longitude, y = latitude).

    Attributes
    ----------
    inclusions : list of shapely Polygon
        Their union is the area (holes, if any, are also listed in ``exclusions``).
    exclusions : list of shapely Polygon
        Never entered.
    circles : list of (lat, lon, radius_m, inclusion)
        QGroundControl geofence circles (buffered once projected, in metres).
    source : str
    """

    inclusions: list[Polygon]
    exclusions: list[Polygon]
    circles: list[tuple[float, float, float, bool]]
    source: str

    def project(self, crs: str) -> tuple[shapely.Geometry, shapely.Geometry | None]:
        """(area, exclusions) in ``crs`` metres; exclusions None when there are none."""
        tf = Transformer.from_crs("EPSG:4326", crs, always_xy=True)

        def proj(poly: Polygon) -> Polygon:
            return shapely.transform(poly, lambda xy: np.c_[tf.transform(xy[:, 0], xy[:, 1])])

        inc = [proj(p) for p in self.inclusions]
        exc = [proj(p) for p in self.exclusions]
        for lat, lon, radius, inclusion in self.circles:
            x, y = tf.transform(lon, lat)
            (inc if inclusion else exc).append(Point(x, y).buffer(radius, quad_segs=32))
        region = shapely.union_all(inc)
        cut = shapely.union_all(exc) if exc else None
        if cut is not None:
            region = region.difference(cut)
        if region.is_empty or region.area <= 0:
            raise InputError(f"{self.source}: the exclusions cover the whole area")
        return region, cut


def _ring(coords, label: str, what: str, latlon: bool) -> list[tuple[float, float]]:
    """A ring's (lon, lat) points from GeoJSON [lon, lat] or Plan [lat, lon] pairs."""
    try:
        pts = [(float(c[1]), float(c[0])) if latlon else (float(c[0]), float(c[1])) for c in coords]
    except (TypeError, ValueError, IndexError):
        raise InputError(f"{label}: {what} has coordinates that are not number pairs") from None
    arr = np.array(pts)
    if len(pts) < 3 or not np.isfinite(arr).all():
        raise InputError(f"{label}: {what} needs at least 3 finite points")
    if (np.abs(arr[:, 0]) > 180).any() or (np.abs(arr[:, 1]) > 90).any():
        order = "[lat, lon]" if latlon else "[lon, lat] (RFC 7946)"
        raise InputError(f"{label}: {what} has coordinates beyond ±180°/±90°; expected {order}")
    return pts


def _valid(poly: Polygon, label: str, what: str) -> Polygon:
    if not poly.is_valid or poly.area <= 0:
        raise InputError(f"{label}: {what} is not a valid polygon (it crosses itself or is flat)")
    return poly


def _from_geojson(doc: dict, label: str) -> Area:
    geoms = []
    kind = doc.get("type")
    if kind == "FeatureCollection":
        geoms = [f.get("geometry") for f in doc.get("features", []) if isinstance(f, dict)]
    elif kind == "Feature":
        geoms = [doc.get("geometry")]
    else:
        geoms = [doc]
    inclusions, exclusions = [], []
    for i, g in enumerate(geoms):
        if not isinstance(g, dict) or g.get("type") not in ("Polygon", "MultiPolygon"):
            got = g.get("type") if isinstance(g, dict) else type(g).__name__
            raise InputError(f"{label}: geometry {i} is {got}; expected a Polygon or MultiPolygon")
        parts = g.get("coordinates")
        if not isinstance(parts, list) or not parts:
            raise InputError(f"{label}: geometry {i} has no coordinates")
        polys = [parts] if g["type"] == "Polygon" else parts
        for j, rings in enumerate(polys):
            what = f"polygon {i}.{j}"
            if not isinstance(rings, list) or not rings:
                raise InputError(f"{label}: {what} has no rings")
            shell = _ring(rings[0], label, what, latlon=False)
            holes = [_ring(r, label, f"{what} hole {h}", False) for h, r in enumerate(rings[1:])]
            inclusions.append(_valid(Polygon(shell), label, what))
            exclusions.extend(_valid(Polygon(h), label, f"{what} hole") for h in holes)
    if not inclusions:
        raise InputError(f"{label}: no Polygon or MultiPolygon in the file")
    return Area(inclusions, exclusions, [], label)


def _from_plan(doc: dict, label: str) -> Area:
    fence = doc.get("geoFence")
    if not isinstance(fence, dict):
        raise InputError(f"{label}: the Plan file has no geoFence")
    inclusions, exclusions, circles = [], [], []
    for i, item in enumerate(fence.get("polygons") or []):
        if not isinstance(item, dict) or "polygon" not in item:
            raise InputError(f"{label}: geoFence polygon {i} has no 'polygon' list")
        what = f"geoFence polygon {i}"
        poly = _valid(Polygon(_ring(item["polygon"], label, what, latlon=True)), label, what)
        (inclusions if item.get("inclusion", True) else exclusions).append(poly)
    for i, item in enumerate(fence.get("circles") or []):
        try:
            c = item["circle"]
            lat, lon = float(c["center"][0]), float(c["center"][1])
            radius = float(c["radius"])
        except (KeyError, TypeError, ValueError, IndexError):
            raise InputError(
                f"{label}: geoFence circle {i} needs center [lat, lon] and radius"
            ) from None
        if not (abs(lat) <= 90 and abs(lon) <= 180 and radius > 0):
            raise InputError(f"{label}: geoFence circle {i} has an invalid center or radius")
        circles.append((lat, lon, radius, bool(item.get("inclusion", True))))
    if not inclusions and not any(c[3] for c in circles):
        raise InputError(f"{label}: the Plan's geoFence has no inclusion polygon")
    return Area(inclusions, exclusions, circles, label)


def read_area(path: str | Path) -> Area:
    """An :class:`Area` from a GeoJSON file or a QGroundControl ``.plan``."""
    path = Path(path)
    label = f"--area {path}"
    if not path.is_file():
        raise InputError(f"{label}: no such file")
    try:
        doc = json.loads(path.read_text(encoding="utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{label}: not JSON ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise InputError(f"{label}: expected a GeoJSON object or a QGroundControl Plan")
    if doc.get("fileType") == "Plan":
        return _from_plan(doc, label)
    if "type" in doc:
        return _from_geojson(doc, label)
    raise InputError(f"{label}: neither GeoJSON (no 'type') nor a QGroundControl Plan")

"""A rehearsal boat's geofence, as ArduPilot loads and enforces one.

**Loading** (``libraries/GCS_MAVLink/MissionItemProtocol_Fence.cpp``,
``libraries/AC_Fence/AC_PolyFence_loader.cpp``): the items of a ``mission_type`` FENCE
upload are polygons, each a run of MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001) or
_EXCLUSION (5002) vertices whose param1 is the polygon's vertex count (at least 3, the
run exactly that long), and circles (5003 inclusion, 5004 exclusion) of radius param1 >
0 m; a return point (5000) is kept out of the geometry. Anything else is refused with a
MAV_MISSION_RESULT: INVALID_PARAM1 for a bad count or radius, INVALID_PARAM5_X /
INVALID_PARAM6_Y for a latitude or longitude out of range, UNSUPPORTED for another
command.

**Inside** (``AC_PolyFence_loader::breached``): inside every inclusion area (ArduPilot's
default), or any of them with ``union`` (FENCE_OPTIONS "union of inclusion areas"), and
outside every exclusion area.

**Enforcing** (``libraries/AC_Avoidance/AC_Avoid.cpp``, fence avoidance): a move that
would leave the fence is cut where it meets the edge; a boat already outside is not held
back (AC_Avoid gives up once the fence is breached; FENCE_ACTION is not simulated).

The geometry is in the boat's local metric frame (metres east and north of its start);
circles are 256-gon approximations (within 0.01 % of the radius).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import shapely

from aslap.live.link import mavlink

POLYGON = (
    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
)
CIRCLE = (
    mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
)
INCLUSION = (POLYGON[0], CIRCLE[0])
RETURN_POINT = mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT


@dataclass(frozen=True)
class Fence:
    """An accepted geofence: ``polygons`` as (inclusion, ((lat, lon), …)) and ``circles``
    as (inclusion, lat, lon, radius in metres), in upload order."""

    polygons: tuple = ()
    circles: tuple = ()

    @classmethod
    def from_items(cls, items: list) -> Fence | int:
        """The fence in MISSION_ITEM_INT ``items``, or the MAV_MISSION_RESULT that refuses
        them (see the module notes)."""
        polygons, circles, i = [], [], 0
        while i < len(items):
            it = items[i]
            if it.command not in (*POLYGON, *CIRCLE, RETURN_POINT):
                return mavlink.MAV_MISSION_UNSUPPORTED
            n, p1 = 1, it.param1
            if it.command in POLYGON:
                if not (math.isfinite(p1) and p1 == int(p1) and 3 <= p1 <= len(items) - i):
                    return mavlink.MAV_MISSION_INVALID_PARAM1
                n = int(p1)
            group = items[i : i + n]
            if any(g.command != it.command or g.param1 != it.param1 for g in group):
                return mavlink.MAV_MISSION_INVALID_PARAM1
            for g in group:
                if abs(g.x) > 90e7:
                    return mavlink.MAV_MISSION_INVALID_PARAM5_X
                if abs(g.y) > 180e7:
                    return mavlink.MAV_MISSION_INVALID_PARAM6_Y
            if it.command in POLYGON:
                pts = tuple((g.x / 1e7, g.y / 1e7) for g in group)
                polygons.append((it.command in INCLUSION, pts))
            elif it.command in CIRCLE:
                if not it.param1 > 0:
                    return mavlink.MAV_MISSION_INVALID_PARAM1
                circles.append((it.command in INCLUSION, it.x / 1e7, it.y / 1e7, float(it.param1)))
            i += n
        return cls(tuple(polygons), tuple(circles))

    def region(self, to_xy: Callable[[float, float], tuple[float, float]], union: bool) -> Region:
        """The fence in the local frame ``to_xy(lat, lon) → (x, y)`` (metres)."""
        incl, excl = [], []
        for inclusion, pts in self.polygons:
            shape = shapely.make_valid(shapely.Polygon([to_xy(a, b) for a, b in pts]))
            (incl if inclusion else excl).append(shape)
        for inclusion, lat, lon, radius in self.circles:
            shape = shapely.Point(to_xy(lat, lon)).buffer(radius, quad_segs=64)
            (incl if inclusion else excl).append(shape)
        inside = None
        if incl:
            inside = shapely.union_all(incl) if union else shapely.intersection_all(incl)
        return Region(inside, shapely.union_all(excl) if excl else None)

    def as_record(self) -> dict:
        """The fence as JSON-ready lists (the ``fence`` event of ``aslap boats --record``)."""
        return {
            "polygons": [[list(p) for p in pts] for _, pts in self.polygons],
            "inclusion": [inc for inc, _ in self.polygons],
            "circles": [[lat, lon, r, inc] for inc, lat, lon, r in self.circles],
        }


class Region:
    """Where a fenced boat may go: inside ``inside`` (None: anywhere) and outside
    ``outside`` (None: nothing excluded), local metres."""

    def __init__(self, inside, outside):
        self.inside, self.outside = inside, outside
        for g in (inside, outside):
            if g is not None:
                shapely.prepare(g)

    def allows(self, x: float, y: float) -> bool:
        if self.inside is not None and not shapely.contains_xy(self.inside, x, y):
            return False
        return self.outside is None or not shapely.intersects_xy(self.outside, x, y)

    def _clear(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        """Whether the straight move a → b stays in the region."""
        line = shapely.LineString([a, b])
        if self.inside is not None and not shapely.covers(self.inside, line):
            return False
        return self.outside is None or not shapely.intersects(self.outside, line)

    def clip(self, a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
        """The end of the move a → b, cut where it would first leave the region (to
        1e-9 of its length); b itself if a is already outside."""
        if not self.allows(*a) or self._clear(a, b):
            return b
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = (lo + hi) / 2
            if self._clear(a, (a[0] + mid * (b[0] - a[0]), a[1] + mid * (b[1] - a[1]))):
                lo = mid
            else:
                hi = mid
        return a[0] + lo * (b[0] - a[0]), a[1] + lo * (b[1] - a[1])

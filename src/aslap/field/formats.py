"""Files a ground station opens: GeoJSON points, QGroundControl Plan and WPL 110.

Conventions (DESIGN.md, "field sessions"): a Plan file writes [lat, lon]; GeoJSON
(RFC 7946, WGS 84) writes [lon, lat]. Plan files target ArduPilot (``firmwareType`` 3)
surface boats (``vehicleType`` 11); the waypoint is one ``NAV_WAYPOINT`` (command 16) in
the relative-altitude frame (3) at altitude 0.
"""

from __future__ import annotations

import numpy as np
import shapely

from aslap.io import json_text

NAV_WAYPOINT = 16
FRAME_GLOBAL = 0
FRAME_RELATIVE_ALT = 3
FIRMWARE_ARDUPILOT = 3
VEHICLE_SURFACE_BOAT = 11
CRUISE_SPEED_M_S = 1.5


def waypoints_geojson(rows: list[dict], step: int, latent: dict | None = None) -> dict:
    """A FeatureCollection, one Point per robot (``kind`` "waypoint"): ``rows`` of robot,
    sensor, lat, lon, cell, expected_gain; then, with ``latent`` (a
    :meth:`~aslap.field.latent.LatentSample.to_dict`), one Point of ``kind`` "latent"
    where the next latent sample would pay most."""
    features = [
        {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": [float(r["lon"]), float(r["lat"])]},
            "properties": {
                "kind": "waypoint",
                "robot": int(r["robot"]),
                "sensor": str(r["sensor"]),
                "cell": int(r["cell"]),
                "expected_gain": float(r["expected_gain"]),
                "step": int(step),
            },
        }
        for r in rows
    ]
    if latent is not None:
        where = {"lat", "lon"}
        features.append(
            {
                "type": "Feature",
                "geometry": {
                    "type": "Point",
                    "coordinates": [float(latent["lon"]), float(latent["lat"])],
                },
                "properties": {"kind": "latent"}
                | {k: v for k, v in latent.items() if k not in where}
                | {"step": int(step)},
            }
        )
    return {"type": "FeatureCollection", "features": features}


def fence_polygons(model) -> list[dict]:
    """The model's area as QGroundControl geofence polygons ([lat, lon] vertices):
    inclusion for each part of the area, exclusion for each exclusion polygon."""
    out = []

    def ring(poly, inclusion: bool) -> dict:
        xy = np.asarray(poly.exterior.coords)[:-1]
        lat, lon = model.to_degrees(xy[:, 0], xy[:, 1])
        pts = [[float(a), float(b)] for a, b in zip(lat, lon, strict=True)]
        return {"inclusion": inclusion, "polygon": pts, "version": 1}

    for part in shapely.get_parts(model.region):
        out.append(ring(shapely.Polygon(part.exterior), True))
    if model.exclusions is not None:
        for part in shapely.get_parts(model.exclusions):
            out.append(ring(part, False))
    return out


def qgc_plan(
    home: tuple[float, float], waypoint: tuple[float, float], acceptance_m: float, fence: list
) -> dict:
    """A QGroundControl Plan: home at the boat's position, one NAV_WAYPOINT, the area as
    its geofence."""
    lat, lon = waypoint
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "aslap",
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE_ARDUPILOT,
            "vehicleType": VEHICLE_SURFACE_BOAT,
            "cruiseSpeed": CRUISE_SPEED_M_S,
            "hoverSpeed": CRUISE_SPEED_M_S,
            "plannedHomePosition": [float(home[0]), float(home[1]), 0.0],
            "items": [
                {
                    "type": "SimpleItem",
                    "command": NAV_WAYPOINT,
                    "frame": FRAME_RELATIVE_ALT,
                    # hold (s), acceptance radius (m), pass radius (m), yaw, lat, lon, alt
                    "params": [0, float(acceptance_m), 0, None, float(lat), float(lon), 0],
                    "autoContinue": True,
                    "doJumpId": 1,
                    "AltitudeMode": 1,
                    "Altitude": 0,
                    "AMSLAltAboveTerrain": None,
                }
            ],
        },
        "geoFence": {"version": 2, "polygons": fence, "circles": []},
        "rallyPoints": {"version": 2, "points": []},
    }


def qgc_wpl(home: tuple[float, float], waypoint: tuple[float, float], acceptance_m: float) -> str:
    """The same mission in QGC WPL 110 text: a home row (index 0) and the waypoint.

    Columns (tab-separated): index, current, frame, command, param1–4, lat, lon, alt,
    autocontinue."""
    rows = [
        (0, 1, FRAME_GLOBAL, NAV_WAYPOINT, 0, 0, 0, 0, home[0], home[1], 0, 1),
        (1, 0, FRAME_RELATIVE_ALT, NAV_WAYPOINT, 0, acceptance_m, 0, 0, *waypoint, 0, 1),
    ]
    lines = ["QGC WPL 110"]
    for r in rows:
        head = "\t".join(str(int(v)) for v in r[:4])
        params = "\t".join(f"{float(v):.6f}" for v in r[4:8])
        pos = f"{float(r[8]):.8f}\t{float(r[9]):.8f}\t{float(r[10]):.6f}"
        lines.append(f"{head}\t{params}\t{pos}\t{int(r[11])}")
    return "\n".join(lines) + "\n"


def read_wpl(text: str) -> list[tuple[float, float]]:
    """(lat, lon) of every row of a QGC WPL 110 file (home first)."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines or not lines[0].startswith("QGC WPL 110"):
        raise ValueError("not a QGC WPL 110 file")
    out = []
    for ln in lines[1:]:
        f = ln.split("\t")
        out.append((float(f[8]), float(f[9])))
    return out


def dumps(doc: dict) -> str:
    """A document as aslap writes JSON (:func:`aslap.io.json_text`)."""
    return json_text(doc)

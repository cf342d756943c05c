"""Latitude/longitude to a local metric CRS (UTM, zone chosen from the data)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from pyproj import CRS, Transformer

Array = NDArray[np.float64]


def utm_crs_for(lat: Array, lon: Array) -> CRS:
    """The WGS 84 / UTM zone CRS containing the data's median position."""
    lat0, lon0 = float(np.median(lat)), float(np.median(lon))
    zone = int(np.floor((lon0 + 180.0) / 6.0)) % 60 + 1
    epsg = (32600 if lat0 >= 0 else 32700) + zone
    return CRS.from_epsg(epsg)


def project(lat: Array, lon: Array) -> tuple[Array, Array, str]:
    """Project WGS 84 degrees to UTM metres.

    Returns
    -------
    x, y : ndarray of shape (m,)
        Easting and northing in metres.
    crs : str
        The target CRS as ``"EPSG:326zz"``.
    """
    crs = utm_crs_for(lat, lon)
    tf = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    x, y = tf.transform(np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64))
    return np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64), crs.to_string()

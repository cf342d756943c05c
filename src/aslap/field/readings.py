"""Readings as they come off the boats: ``robot,time,lat,lon,value`` tables.

``time`` is read by :func:`aslap.data.times.parse_times`: plain numbers are seconds on
any epoch; epoch stamps in ms, µs or ns (recognised by their magnitude) and ISO 8601
times become seconds since 1970-01-01 UTC. An ISO time without a zone is refused unless
the session's time zone (``timezone``, an IANA name) is given, in which case it is that
zone's wall time. ``value`` is the robot's own sensor reading in physical units.

Anything that makes the whole table unusable (a missing column, an unknown robot, a NaN
or inf value, a malformed or zone-less time, an impossible fix) is an
:class:`~aslap.errors.InputError` naming the first offending line.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from aslap.data.tables import read_table
from aslap.data.times import parse_times
from aslap.errors import InputError

COLUMNS = ("robot", "time", "lat", "lon", "value")


def to_frame(
    raw: pd.DataFrame, n_robots: int, label: str, timezone: str | None = None
) -> pd.DataFrame:
    """Validate a table of strings or numbers with :data:`COLUMNS` (any case, any order,
    other columns ignored): robot (int), time (s), lat, lon, value (float64).

    ``timezone`` (an IANA name) is the zone of ISO times written without one; without it
    such a time is an :class:`~aslap.errors.InputError`.
    """
    return pd.DataFrame(to_arrays(raw, n_robots, label, timezone))


def to_arrays(
    raw: pd.DataFrame, n_robots: int, label: str, timezone: str | None = None
) -> dict[str, np.ndarray]:
    """:func:`to_frame`'s columns as arrays (what a session's hot path takes)."""
    names = {str(c).strip().lower(): c for c in raw.columns}
    missing = [c for c in COLUMNS if c not in names]
    if missing:
        have = ", ".join(map(str, raw.columns)) or "none"
        raise InputError(
            f"{label}: no column {', '.join(missing)} (need {','.join(COLUMNS)}; columns are: "
            f"{have})"
        )
    if len(raw) == 0:
        raise InputError(f"{label}: no readings (the table has a header but no rows)")
    df = {c: raw[names[c]] for c in COLUMNS}

    def numbers(col: str) -> np.ndarray:
        s = df[col]
        if pd.api.types.is_numeric_dtype(s):
            v = s.to_numpy(dtype=np.float64)
        else:
            v = pd.to_numeric(s.astype(str).str.strip(), errors="coerce")
            v = v.to_numpy(dtype=np.float64)
        bad = ~np.isfinite(v)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"{label}: line {i + 2}: {col} {str(s.iloc[i]).strip()!r} is not a finite number"
            )
        return v

    robot = numbers("robot")
    lat, lon, value = numbers("lat"), numbers("lon"), numbers("value")
    bad = (robot != np.round(robot)) | (robot < 0) | (robot >= n_robots)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{label}: line {i + 2}: unknown robot {df['robot'].iloc[i]!s} (the session's "
            f"robots are 0..{n_robots - 1})"
        )
    bad = (np.abs(lat) > 90) | (np.abs(lon) > 180)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{label}: line {i + 2}: ({lat[i]}, {lon[i]}) is not a latitude, longitude fix"
        )
    return {
        "robot": robot.astype(np.int64),
        "time": parse_times(df["time"], label, timezone),
        "lat": lat,
        "lon": lon,
        "value": value,
    }


def read_readings(
    path: str | Path, n_robots: int, timezone: str | None = None
) -> tuple[pd.DataFrame, tuple[str, ...]]:
    """A readings CSV (delimiter, decimal mark and encoding detected), validated; and
    the notes on how it was read. ``timezone`` as in :func:`to_frame`."""
    label = str(path)
    table = read_table(path)
    return to_frame(table.frame, n_robots, label, timezone), table.notes

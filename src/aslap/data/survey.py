"""Survey logs: a table of co-located samples with metric positions.

A survey is the historical data 𝒟 = (𝒳_𝒟, d_0, …, d_S) of the paper: positions of the
samples and, at each, the values of every chosen observable and of the latent quantity.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from aslap.data.geodesy import project
from aslap.data.tables import read_table
from aslap.data.times import survey_times
from aslap.errors import InputError

Array = NDArray[np.float64]

PREFIX = "field."
LAT_NAMES = ("latitude", "lat")
LON_NAMES = ("longitude", "lon", "lng", "long")
TIME_NAMES = ("%time", "time", "timestamp", "stamp", "header.stamp", "datetime")
# A fix whose distance to both neighbours implies a faster move than this is a GPS jump
# (survey boats and rovers move at a few m/s).
MAX_SPEED_M_S = 15.0
# A chosen column with more than this fraction of non-numeric rows is an error, not noise.
MAX_BAD_FRACTION = 0.5
# Defaults for Lac-Hertel-shaped logs (YSI EXO sonde): temperature and pH → ORP.
SONDE_DEFAULTS = (("temp_c", "ph"), "orp")


@dataclass(frozen=True)
class Survey:
    """Co-located samples of several quantities at metric positions.

    Attributes
    ----------
    xy : ndarray of shape (m, 2)
        Sample positions in metres (easting, northing) in ``crs``.
    values : pandas.DataFrame
        One float64 column per chosen quantity (observables first, then the latent),
        m rows.
    observables : tuple of str
        The S observable columns, in sensor order.
    latent : str
        The latent column.
    crs : str
        The CRS of ``xy`` (``"EPSG:…"``, or a description for synthetic surveys).
    source : str
        Where the survey came from (a path or a scenario name).
    dropped : dict of str to int
        Rows dropped while cleaning, by reason.
    notes : dict of str to int
        Rows kept but repaired (e.g. put back in time order), by what was done.
    remarks : tuple of str
        How the file was read, where a user should know (an encoding other than UTF-8,
        decimal commas).
    """

    xy: Array
    values: pd.DataFrame
    observables: tuple[str, ...]
    latent: str
    crs: str
    source: str
    dropped: dict[str, int] = field(default_factory=dict)
    notes: dict[str, int] = field(default_factory=dict)
    remarks: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.xy.ndim != 2 or self.xy.shape[1] != 2:
            raise ValueError(f"xy must have shape (m, 2), got {self.xy.shape}")
        if len(self.values) != len(self.xy):
            raise ValueError(f"values has {len(self.values)} rows, xy has {len(self.xy)}")
        if self.latent in self.observables:
            raise InputError(
                f"the latent column {self.latent!r} is also an observable "
                f"({', '.join(self.observables)}); choose others with --observables"
            )
        if len(set(self.observables)) != len(self.observables):
            raise InputError(f"an observable is chosen twice: {', '.join(self.observables)}")

    @property
    def n_samples(self) -> int:
        return len(self.xy)

    def column(self, name: str) -> Array:
        return self.values[name].to_numpy(dtype=np.float64)


def _strip(name: str) -> str:
    name = name.strip()
    return name[len(PREFIX) :] if name.startswith(PREFIX) else name


def _resolve(name: str, columns: list[str], path: str, what: str) -> str:
    """Find ``name`` among the (prefix-stripped) ``columns``; error lists what exists."""
    key = _strip(name)
    if key in columns:
        return key
    lowered = {c.lower(): c for c in columns}
    if key.lower() in lowered:
        return lowered[key.lower()]
    raise InputError(f"{path}: no column {name!r} for {what}; columns are: {', '.join(columns)}")


def _detect(
    columns: list[str], names: tuple[str, ...], given: str | None, path: str, what: str
) -> str:
    if given is not None:
        return _resolve(given, columns, path, what)
    for c in columns:
        if c.lower() in names:
            return c
    raise InputError(
        f"{path}: cannot find a {what} column (tried {', '.join(names)}); "
        f"name it with --{what[:3]}-column; columns are: {', '.join(columns)}"
    )


def _choose_columns(
    columns: list[str],
    observables: tuple[str, ...] | None,
    latent: str | None,
    label: str,
) -> tuple[tuple[str, ...], str]:
    """The observable and latent columns: those named, else the sonde defaults; distinct."""
    if observables is None or latent is None:
        default_obs, default_lat = SONDE_DEFAULTS
        have = set(columns)
        if observables is None and set(default_obs) <= have:
            observables = default_obs
        if latent is None and default_lat in have:
            latent = default_lat
        if observables is None or latent is None:
            raise InputError(
                f"{label}: name the sensor columns with --observables and the latent with "
                f"--latent; columns are: {', '.join(columns)}"
            )
    obs = tuple(_resolve(o, columns, label, "an observable") for o in observables)
    lat_name = _resolve(latent, columns, label, "the latent")
    chosen = [*obs, lat_name]
    if len(set(chosen)) != len(chosen):
        raise InputError(
            f"{label}: a column is chosen twice among {', '.join(chosen)}; "
            "the latent must not be an observable"
        )
    return obs, lat_name


def _to_numbers(raw: pd.DataFrame, used: list[str]) -> pd.DataFrame:
    """The ``used`` columns as numbers: non-numeric and infinite entries become NaN."""
    numeric = raw[used].apply(lambda s: pd.to_numeric(s.str.strip(), errors="coerce"))
    return numeric.replace([np.inf, -np.inf], np.nan)


def _check_numeric(bad: pd.DataFrame, checked: list[str], label: str) -> None:
    """Raise where a checked column has no numeric value, or mostly none."""
    n = len(bad)
    for col in checked:
        k = int(bad[col].sum())
        if k == n:
            raise InputError(f"{label}: column {col!r} has no numeric value")
        if k > MAX_BAD_FRACTION * n:
            raise InputError(
                f"{label}: column {col!r} is mostly not numbers ({k} of {n} rows); "
                "is it the right column?"
            )


def _invalid_fixes(numeric: pd.DataFrame, lat: str, lon: str, label: str) -> pd.Series:
    """The GPS fixes outside the valid ranges, or at the receiver's "no fix" (0, 0);
    raise where they are most of the rows."""
    n = len(numeric)
    la, lo = numeric[lat], numeric[lon]
    invalid = (la.abs() > 90) | (lo.abs() > 180) | ((la == 0) & (lo == 0))
    if int(invalid.sum()) > MAX_BAD_FRACTION * n:
        raise InputError(
            f"{label}: {int(invalid.sum())} of {n} GPS fixes are invalid (latitude beyond "
            f"±90°, longitude beyond ±180°, or 0, 0) in {lat!r}/{lon!r}; name the columns "
            "with --lat-column / --lon-column"
        )
    return invalid


def _drop_bad_rows(
    numeric: pd.DataFrame,
    bad: pd.DataFrame,
    invalid: pd.Series,
    checked: list[str],
    time_col: str | None,
) -> tuple[pd.DataFrame, dict[str, int]]:
    """Drop rows with a missing value, an invalid fix or a repeated time; count by reason."""
    reasons = {f"missing or non-numeric {col}": bad[col] for col in checked}
    reasons["invalid GPS fix (beyond ±90°/±180° or at 0, 0)"] = invalid & ~bad.any(axis=1)
    drop = bad.any(axis=1) | invalid
    if time_col is not None and numeric[time_col].notna().mean() > 1 - MAX_BAD_FRACTION:
        t = numeric[time_col]
        dup = t.duplicated(keep="first") & t.notna() & ~drop
        reasons["duplicate timestamp"] = dup
        drop |= dup
    dropped: dict[str, int] = {}
    for reason, mask in reasons.items():
        k = int(mask.sum())
        if k:
            dropped[reason] = k
    return numeric[~drop], dropped


def _in_time_order(
    clean: pd.DataFrame, time_col: str | None
) -> tuple[pd.DataFrame, dict[str, int]]:
    """Rows put back in time order (stable) when every row has a time; the note of it."""
    notes: dict[str, int] = {}
    if time_col is not None and clean[time_col].notna().all() and len(clean) > 1:
        order = np.argsort(clean[time_col].to_numpy(), kind="stable")
        moved = int((order != np.arange(len(order))).sum())
        if moved:
            notes["rows out of time order, put back in order"] = moved
            clean = clean.iloc[order]
    return clean.reset_index(drop=True), notes


def load_survey(
    path: str | Path,
    observables: tuple[str, ...] | None = None,
    latent: str | None = None,
    *,
    lat_column: str | None = None,
    lon_column: str | None = None,
) -> Survey:
    """Load a sonde log (CSV with latitude/longitude columns) as a :class:`Survey`.

    Column names match with or without the ``field.`` prefix of ROS bag exports. For
    logs with ``temp_c``, ``ph`` and ``orp`` columns the defaults are observables
    ``temp_c, ph`` and latent ``orp``. Rows with a missing or non-numeric value in a
    chosen column are dropped and counted in :attr:`Survey.dropped`.
    """
    path = Path(path)
    label = str(path)
    table = read_table(path)
    raw = table.frame
    raw.columns = [_strip(str(c)) for c in raw.columns]
    columns = list(raw.columns)
    if len(raw) == 0:
        raise InputError(f"{label}: the file has a header but no rows")

    lat = _detect(columns, LAT_NAMES, lat_column, label, "latitude")
    lon = _detect(columns, LON_NAMES, lon_column, label, "longitude")
    obs, lat_name = _choose_columns(columns, observables, latent, label)
    chosen = [*obs, lat_name]

    time_col = next((c for c in columns if c.lower() in TIME_NAMES), None)
    checked = [*chosen, lat, lon]
    numeric = _to_numbers(raw, checked)
    if time_col is not None:  # seconds, by the rules of every time column
        numeric[time_col] = survey_times(raw[time_col])
    bad = numeric[checked].isna()
    _check_numeric(bad, checked, label)
    invalid = _invalid_fixes(numeric, lat, lon, label)
    clean, dropped = _drop_bad_rows(numeric, bad, invalid, checked, time_col)
    clean, notes = _in_time_order(clean, time_col)
    if len(clean) < 10:
        raise InputError(f"{label}: only {len(clean)} usable rows; at least 10 are needed")
    x, y, crs = project(clean[lat].to_numpy(), clean[lon].to_numpy())
    jumps = _gps_jumps(np.c_[x, y], clean[time_col].to_numpy() if time_col else None)
    if jumps.any():
        dropped["GPS jump (impossible speed)"] = int(jumps.sum())
        clean, x, y = clean[~jumps].reset_index(drop=True), x[~jumps], y[~jumps]
    values = clean[chosen].astype(np.float64)
    for col in chosen:
        if np.ptp(values[col].to_numpy()) == 0:
            raise InputError(f"{label}: column {col!r} is constant; it carries no information")
    return Survey(np.c_[x, y], values, obs, lat_name, crs, label, dropped, notes, table.notes)


def _gps_jumps(xy: Array, t: Array | None) -> NDArray[np.bool_]:
    """Isolated GPS spikes: fixes far from both neighbours while the neighbours are close
    to each other (the track jumps out and back). "Far" is more than 20 median steps and
    50 m and, when times ``t`` (seconds, :func:`~aslap.data.times.survey_times`) are
    known, also faster than MAX_SPEED_M_S."""
    out = np.zeros(len(xy), dtype=bool)
    if len(xy) < 3:
        return out
    d_prev = np.r_[np.inf, np.hypot(*np.diff(xy, axis=0).T)]
    d_next = np.r_[d_prev[1:], np.inf]
    d_skip = np.r_[np.inf, np.hypot(*(xy[2:] - xy[:-2]).T), np.inf]  # neighbours' distance
    if t is not None and np.isfinite(t).all():
        dt = np.maximum(np.diff(t.astype(np.float64)), 1e-9)
        v_prev = np.r_[np.inf, d_prev[1:] / dt]
        v_next = np.r_[v_prev[1:], np.inf]
        v_skip = np.r_[np.inf, d_skip[1:-1] / (dt[1:] + dt[:-1]), np.inf]
        out = (v_prev > MAX_SPEED_M_S) & (v_next > MAX_SPEED_M_S) & (v_skip <= MAX_SPEED_M_S)
    else:
        out = np.ones(len(xy), dtype=bool)
    limit = max(20 * float(np.median(d_prev[1:])), 50.0)
    out &= (d_prev > limit) & (d_next > limit) & (d_skip <= limit)
    out[[0, -1]] = False  # an end fix has one neighbour: not enough to call it a jump
    return out

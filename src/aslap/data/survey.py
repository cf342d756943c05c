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
from aslap.errors import InputError

Array = NDArray[np.float64]

PREFIX = "field."
LAT_NAMES = ("latitude", "lat")
LON_NAMES = ("longitude", "lon", "lng", "long")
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
    """

    xy: Array
    values: pd.DataFrame
    observables: tuple[str, ...]
    latent: str
    crs: str
    source: str
    dropped: dict[str, int] = field(default_factory=dict)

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
    if not path.is_file():
        raise InputError(f"{label}: no such file")
    try:
        raw = pd.read_csv(path, dtype=str, keep_default_na=False, encoding="utf-8-sig")
    except pd.errors.EmptyDataError:
        raise InputError(f"{label}: the file is empty") from None
    except (UnicodeDecodeError, pd.errors.ParserError, OSError) as exc:
        msg = str(exc).splitlines()[0]
        raise InputError(f"{label}: cannot read as CSV ({msg})") from None
    raw.columns = [_strip(str(c)) for c in raw.columns]
    columns = list(raw.columns)
    if len(raw) == 0:
        raise InputError(f"{label}: the file has a header but no rows")

    lat = _detect(columns, LAT_NAMES, lat_column, label, "latitude")
    lon = _detect(columns, LON_NAMES, lon_column, label, "longitude")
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

    numeric = raw[[*chosen, lat, lon]].apply(
        lambda s: pd.to_numeric(s.str.strip(), errors="coerce")
    )
    numeric = numeric.replace([np.inf, -np.inf], np.nan)
    dropped: dict[str, int] = {}
    bad = numeric.isna()
    for col in [*chosen, lat, lon]:
        if bad[col].all():
            raise InputError(f"{label}: column {col!r} has no numeric value")
    any_bad = bad.any(axis=1)
    if any_bad.any():
        for col in [*chosen, lat, lon]:
            k = int(bad[col].sum())
            if k:
                dropped[f"missing or non-numeric {col}"] = k
    clean = numeric[~any_bad].reset_index(drop=True)
    if len(clean) < 10:
        raise InputError(f"{label}: only {len(clean)} usable rows; at least 10 are needed")
    x, y, crs = project(clean[lat].to_numpy(), clean[lon].to_numpy())
    values = clean[chosen].astype(np.float64)
    for col in chosen:
        if np.ptp(values[col].to_numpy()) == 0:
            raise InputError(f"{label}: column {col!r} is constant; it carries no information")
    return Survey(np.c_[x, y], values, obs, lat_name, crs, label, dropped)

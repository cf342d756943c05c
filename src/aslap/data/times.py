"""Times as field logs write them: seconds, epoch stamps in ms / µs / ns, or ISO 8601.

:func:`parse_times` is the one parser of a time column; it returns seconds (float64).
:func:`survey_times` reads a survey's time column by the same rules, forgiving where a
survey must be (its rows are kept, and only ordered, de-duplicated and timed with it).

Numbers
    Plain numbers are seconds on any epoch (0, 1, 2 from the mission's start are fine)
    and are returned as they are. Epoch stamps in milliseconds, microseconds or
    nanoseconds are recognised by the magnitude of the column (:func:`epoch_scale`) and
    rescaled to seconds since 1970-01-01 UTC. Numbers written as strings count as numbers.
ISO 8601
    Converted to seconds since 1970-01-01 UTC. A time with a zone (``Z`` or ``±HH:MM``)
    keeps it. A time without one is refused unless a ``timezone`` (an IANA name such as
    ``America/Toronto``, or ``UTC``) is given, in which case it is that zone's wall time;
    a wall time that the zone skips or repeats at a daylight-saving change is refused.

Every refusal is an :class:`~aslap.errors.InputError` naming the first offending line
(the header is line 1, so row ``i`` is line ``i + 2``).
"""

from __future__ import annotations

import re
from datetime import datetime
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from aslap.errors import InputError

# Epoch units by the magnitude they reach. Epoch seconds are ~1.8e9 now and stay below 1e11
# until the year 5138; an epoch stamp in ms, µs or ns passes 1e11, 1e14 or 1e17 once it is
# later than 1e8 s (1973-03-03), so for instants between 1973 and 5138 the bands do not
# overlap and the largest |value| of a column tells its unit. (threshold, divisor, name)
EPOCH_UNITS = (
    (1e17, 10**9, "epoch nanoseconds"),
    (1e14, 10**6, "epoch microseconds"),
    (1e11, 10**3, "epoch milliseconds"),
)
_UNIT_NAMES = ("seconds", *(name for _, _, name in reversed(EPOCH_UNITS)))
_THRESHOLDS = tuple(t for t, _, _ in reversed(EPOCH_UNITS))
_DIVISORS = (1, *(d for _, d, _ in reversed(EPOCH_UNITS)))
# A zone at the end of an ISO 8601 time: Z, ±HH, ±HHMM or ±HH:MM after the time of day
# (a date alone has no time of day, so its "-01" is a day, not a zone).
_ZONE = re.compile(r"[T ]\d{2}(?::?\d{2}){0,2}(?:\.\d+)?\s*(?:Z|[+-]\d{2}(?::?\d{2})?)$")
_UTC_EPOCH = pd.Timestamp("1970-01-01", tz="UTC")
_ZONE_HINT = "an IANA name such as America/Toronto, or UTC"


def validate_timezone(name: str) -> str:
    """``name`` if it is a time zone that :mod:`zoneinfo` knows, else an InputError.

    Parameters
    ----------
    name : str
        An IANA time-zone name (``America/Toronto``, ``UTC``), as given to ``--timezone``.

    Returns
    -------
    str
        ``name`` unchanged.
    """
    try:
        ZoneInfo(name)
    except (ZoneInfoNotFoundError, ValueError, TypeError):
        raise InputError(f"--timezone {name}: unknown time zone ({_ZONE_HINT})") from None
    return name


def epoch_scale(values: ArrayLike) -> int:
    """The divisor that turns a column of numeric times into seconds.

    1 for seconds (any epoch), 10³, 10⁶ or 10⁹ for epoch milliseconds, microseconds or
    nanoseconds, decided by the largest finite |value| (see :data:`EPOCH_UNITS`).

    Parameters
    ----------
    values : array_like of shape (m,)
        The times as numbers.

    Returns
    -------
    int
        The divisor (an exact integer, so integer stamps can be divided exactly).
    """
    v = np.abs(np.asarray(values, dtype=np.float64))
    v = v[np.isfinite(v)]
    if v.size == 0:
        return 1
    return _DIVISORS[_band(v.max())]


def parse_times(raw: pd.Series, label: str, timezone: str | None = None) -> NDArray[np.float64]:
    """Seconds from a column of times (numbers, numbers as strings, or ISO 8601).

    Parameters
    ----------
    raw : pandas.Series of shape (m,)
        The column as read (strings from a file, or numbers from Python).
    label : str
        Where the column came from (a path), for error messages.
    timezone : str, optional
        IANA zone of ISO times written without a zone; without it such a time is an error.

    Returns
    -------
    ndarray of shape (m,)
        float64 seconds: since 1970-01-01 UTC for epoch stamps and ISO times, the numbers
        themselves for plain seconds.
    """
    zone = ZoneInfo(validate_timezone(timezone)) if timezone is not None else None
    if pd.api.types.is_numeric_dtype(raw) and not pd.api.types.is_bool_dtype(raw):
        return _from_numbers(raw, raw, label)
    text = raw.astype(str).str.strip()
    numeric = pd.to_numeric(text, errors="coerce")
    if numeric.notna().all():
        return _from_numbers(numeric, text, label)
    return _from_iso(text, label, zone)


def survey_times(raw: pd.Series) -> NDArray[np.float64]:
    """A survey's time column in seconds, by :func:`parse_times`'s rules where they apply,
    with NaN for an entry it would refuse (the survey drops or ignores such rows rather
    than refusing the file).

    Numbers (or numbers as strings): epoch stamps in ms / µs / ns by the column's
    magnitude (:func:`epoch_scale`) to seconds since 1970; other numbers are seconds, or
    stamps counted from a start in a finer unit, which their typical step tells
    (:func:`step_scale`). A column that is mostly not numbers is read as ISO 8601: a time
    with a zone is that instant; one without is read as UTC wall time (a survey uses only
    the order and the differences of its times, which a single zone keeps).
    """
    text = raw.astype(str).str.strip()
    numbers = pd.to_numeric(text, errors="coerce").replace([np.inf, -np.inf], np.nan)
    if numbers.notna().mean() >= 0.5:
        values = numbers.to_numpy(dtype=np.float64, na_value=np.nan)
        return values / float(epoch_scale(values)) / step_scale(values)
    instants = pd.to_datetime(text, format="ISO8601", utc=True, errors="coerce")
    seconds = (instants - _UTC_EPOCH).dt.total_seconds()
    return seconds.to_numpy(dtype=np.float64, na_value=np.nan)


def step_scale(values: ArrayLike) -> float:
    """The divisor that turns stamps counted from a start (not epoch stamps, which
    :func:`epoch_scale` knows by their magnitude) into seconds, from their typical step:
    a median step of at least 1/100 of 10⁹, 10⁶ or 10³ reads as ns, µs or ms (a sampling
    step under 10 ms is not a sonde's); else 1. Epoch stamps get 1."""
    v = np.asarray(values, dtype=np.float64)
    v = np.unique(v[np.isfinite(v)])
    if epoch_scale(v) != 1 or len(v) < 2:
        return 1.0
    step = float(np.median(np.diff(v)))
    return next((f for f in (1e9, 1e6, 1e3) if step >= f / 100), 1.0)


def _band(magnitude: float | NDArray[np.float64]) -> NDArray[np.intp]:
    """Index into :data:`_UNIT_NAMES` / :data:`_DIVISORS` of an |value| (0: seconds)."""
    return np.searchsorted(_THRESHOLDS, magnitude, side="right")


def _from_numbers(numbers: pd.Series, text: pd.Series, label: str) -> NDArray[np.float64]:
    # A copy: the result must not alias the caller's column (pandas may hand out a view).
    as_float = numbers.to_numpy(dtype=np.float64, na_value=np.nan, copy=True)
    finite = np.isfinite(as_float)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        raise InputError(f"{label}: line {i + 2}: time {str(text.iloc[i])!r} is not finite")
    bands = _band(np.abs(as_float))
    band = int(bands.max())
    misfit = bands != band
    if misfit.any():
        i, j = int(np.flatnonzero(misfit)[0]), int(np.flatnonzero(~misfit)[0])
        raise InputError(
            f"{label}: line {i + 2}: time {str(text.iloc[i])!r} reads as "
            f"{_UNIT_NAMES[bands[i]]} but line {j + 2} {str(text.iloc[j])!r} reads as "
            f"{_UNIT_NAMES[band]}; write every time in the same unit"
        )
    scale = _DIVISORS[band]
    if scale == 1:
        return as_float
    if pd.api.types.is_integer_dtype(numbers):
        # Integer stamps (ns since 1970 are ~1.8e18, beyond float64's exact integers):
        # divide in integers so the whole seconds are exact, then add the fraction.
        unsigned = pd.api.types.is_unsigned_integer_dtype(numbers)
        whole, rest = np.divmod(numbers.to_numpy(dtype=np.uint64 if unsigned else np.int64), scale)
        return whole.astype(np.float64) + rest.astype(np.float64) / scale
    return as_float / scale


def _from_iso(text: pd.Series, label: str, zone: ZoneInfo | None) -> NDArray[np.float64]:
    # utc=True reads every well-formed time, but takes one without a zone as UTC: which
    # times carry a zone is decided from the text.
    instants = pd.to_datetime(text, format="ISO8601", utc=True, errors="coerce")
    malformed = instants.isna().to_numpy()
    zoneless = ~text.str.contains(_ZONE).to_numpy(dtype=bool) & ~malformed
    refused = malformed | zoneless if zone is None else malformed
    if refused.any():
        i = int(np.flatnonzero(refused)[0])
        if malformed[i]:
            raise InputError(
                f"{label}: line {i + 2}: malformed time {text.iloc[i]!r} "
                "(expected seconds or ISO 8601, e.g. 2026-06-01T14:03:07Z)"
            )
        raise InputError(
            f"{label}: line {i + 2}: time {text.iloc[i]!r} has no zone; write it with Z or "
            f"±HH:MM, or give --timezone ZONE ({_ZONE_HINT})"
        )
    out = (instants - _UTC_EPOCH).dt.total_seconds().to_numpy(dtype=np.float64, copy=True)
    if zoneless.any():
        wall = pd.to_datetime(text[zoneless], format="ISO8601")
        local = wall.dt.tz_localize(zone, ambiguous="NaT", nonexistent="NaT")
        lost = local.isna().to_numpy()
        if lost.any():
            k = int(np.flatnonzero(lost)[0])
            i = int(np.flatnonzero(zoneless)[k])
            fault = _dst_fault(text.iloc[i], wall.iloc[k], zone)
            raise InputError(f"{label}: line {i + 2}: {fault}")
        out[zoneless] = (local - _UTC_EPOCH).dt.total_seconds().to_numpy(dtype=np.float64)
    return out


def _dst_fault(text: str, wall: pd.Timestamp, zone: ZoneInfo) -> str:
    """Why the wall time ``wall`` has no single instant in ``zone`` (a DST change)."""
    naive = wall.to_pydatetime()
    early, late = naive.replace(tzinfo=zone, fold=0), naive.replace(tzinfo=zone, fold=1)
    # A skipped wall time does not survive the trip to UTC and back; a repeated one does,
    # with two offsets.
    back = datetime.fromtimestamp(early.timestamp(), zone).replace(tzinfo=None)
    if back != naive:
        what = "does not exist in {} (the clocks skip it at a daylight-saving change)"
    elif early.utcoffset() != late.utcoffset():
        what = "is ambiguous in {} (the clocks pass it twice at a daylight-saving change)"
    else:  # pandas refused it for another reason; say so rather than guess
        what = "has no single instant in {}"
    return f"time {text!r} {what.format(zone.key)}; write it with Z or ±HH:MM"

"""The one time parser (issue 16): epoch units by magnitude, ISO 8601 zones, file lines."""

import calendar
from datetime import UTC, datetime, timedelta
from zoneinfo import ZoneInfo

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from aslap.data.times import epoch_scale, parse_times, survey_times, validate_timezone
from aslap.errors import InputError
from aslap.field.readings import to_arrays

# 2026-06-01T14:03:07Z by hand: 56 years from 1970 with 14 leap days, then Jan–May 2026
# (31 + 28 + 31 + 30 + 31 days), then the time of day.
DAYS = 56 * 365 + 14 + 151
INSTANT = DAYS * 86_400 + 14 * 3600 + 3 * 60 + 7
TORONTO = "America/Toronto"


def parse(values, timezone=None):
    return parse_times(pd.Series(values), "r.csv", timezone)


def test_the_hand_computed_instant_is_right():
    assert INSTANT == 1_780_322_587
    assert datetime(2026, 6, 1, 14, 3, 7, tzinfo=UTC).timestamp() == INSTANT
    assert calendar.timegm((2026, 6, 1, 14, 3, 7)) == INSTANT


@pytest.mark.parametrize("power", [0, 3, 6, 9])
def test_epoch_units_give_the_same_seconds(power):
    stamp = INSTANT * 10**power
    for column in ([str(stamp)], pd.Series([stamp], dtype=np.int64)):
        out = parse(column)
        assert out.dtype == np.float64
        np.testing.assert_allclose(out, [INSTANT], rtol=0, atol=1e-6)
    assert parse(["2026-06-01T14:03:07Z"])[0] == INSTANT


@given(st.integers(min_value=10**8, max_value=9 * 10**9), st.sampled_from([0, 3, 6, 9]))
def test_whole_epoch_seconds_survive_every_unit_exactly(seconds, power):
    assert parse([str(seconds * 10**power)])[0] == seconds


def test_nanosecond_integers_keep_their_whole_seconds():
    out = parse(pd.Series([1_781_000_000_123_456_789], dtype=np.int64))
    whole, frac = divmod(out[0], 1.0)
    assert whole == 1_781_000_000
    np.testing.assert_allclose(frac, 0.123456789, atol=1e-6)


def test_epoch_thresholds_match_their_dates():
    # Epoch seconds stay below 1e11 until the year 5138; a ms / µs / ns stamp passes its
    # threshold at 1e8 s, in March 1973.
    assert (datetime(1970, 1, 1) + timedelta(seconds=1e11)).year == 5138
    assert (datetime(1970, 1, 1) + timedelta(seconds=1e8)).date().isoformat() == "1973-03-03"
    assert [epoch_scale([v]) for v in (1.8e9, 99_999_999_999, 1e11, 1e14, 1e17)] == [
        1,
        1,
        1_000,
        1_000_000,
        1_000_000_000,
    ]
    assert epoch_scale([1.0, -1.78e12]) == 1_000  # the largest |value| decides
    assert epoch_scale([]) == 1 and epoch_scale([np.nan]) == 1


def test_mixed_magnitudes_name_the_first_line_that_does_not_fit():
    column = ["1780322587000", "1780322588000", "1780322589", "1780322590000"]
    with pytest.raises(InputError) as err:
        parse(column)
    assert str(err.value) == (
        "r.csv: line 4: time '1780322589' reads as seconds but line 2 '1780322587000' reads "
        "as epoch milliseconds; write every time in the same unit"
    )


@pytest.mark.parametrize("column", [["0", "1", "2"], [0, 1, 2], [-2.5, 0.0, 7.25]])
def test_relative_seconds_are_unchanged(column):
    out = parse(column)
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, np.asarray(column, dtype=np.float64))


def test_a_time_without_a_zone_is_refused_by_line():
    with pytest.raises(InputError) as err:
        parse(["2026-06-01T14:03:07Z", "2026-06-01T10:00:00"])
    assert str(err.value) == (
        "r.csv: line 3: time '2026-06-01T10:00:00' has no zone; write it with Z or ±HH:MM, "
        "or give --timezone ZONE (an IANA name such as America/Toronto, or UTC)"
    )
    with pytest.raises(InputError, match="line 2: time '2026-06-01' has no zone"):
        parse(["2026-06-01"])  # a date alone is local midnight: no zone either


def test_a_wall_time_is_read_in_the_given_zone():
    summer = parse(["2026-06-01T10:00"], TORONTO)[0]
    assert summer == parse(["2026-06-01T10:00-04:00"])[0]
    assert summer == datetime(2026, 6, 1, 14, 0, tzinfo=UTC).timestamp()
    winter = parse(["2026-01-15T10:00:00"], TORONTO)[0]
    assert winter == datetime(2026, 1, 15, 10, tzinfo=ZoneInfo(TORONTO)).timestamp()
    assert winter == datetime(2026, 1, 15, 15, tzinfo=UTC).timestamp()  # EST, -05:00


def test_zoned_times_keep_their_zone_line_by_line():
    column = ["2026-06-01T14:03:07Z", "2026-06-01T10:03:07", "2026-06-01T16:03:07+02:00"]
    np.testing.assert_array_equal(parse(column, TORONTO), [INSTANT] * 3)
    np.testing.assert_array_equal(parse(column[::2], "Asia/Tokyo"), [INSTANT] * 2)


def test_utc_is_a_zone():
    assert parse(["2026-06-01T14:03:07"], "UTC")[0] == INSTANT
    assert parse(["2026-06-01 14:03:07.5"], "UTC")[0] == INSTANT + 0.5


def test_an_unknown_zone_is_refused_by_name():
    message = (
        "--timezone Mars/Base: unknown time zone (an IANA name such as America/Toronto, or UTC)"
    )
    with pytest.raises(InputError) as err:
        validate_timezone("Mars/Base")
    assert str(err.value) == message
    with pytest.raises(InputError, match="--timezone Mars/Base: unknown time zone"):
        parse(["2026-06-01T14:03:07Z"], "Mars/Base")
    for bad in ("", "../etc", "utc"):
        with pytest.raises(InputError, match="unknown time zone"):
            validate_timezone(bad)
    assert validate_timezone(TORONTO) == TORONTO


def test_daylight_saving_changes_are_refused_by_line():
    with pytest.raises(InputError) as err:
        parse(["2026-03-08T01:30", "2026-03-08T02:30"], TORONTO)
    assert str(err.value) == (
        "r.csv: line 3: time '2026-03-08T02:30' does not exist in America/Toronto (the clocks "
        "skip it at a daylight-saving change); write it with Z or ±HH:MM"
    )
    with pytest.raises(InputError, match="line 2: time '2026-11-01T01:30' is ambiguous in"):
        parse(["2026-11-01T01:30"], TORONTO)
    # With a zone the same wall times are fine: 01:30 EDT and 01:30 EST, an hour apart.
    twice = parse(["2026-11-01T01:30-04:00", "2026-11-01T01:30-05:00"], TORONTO)
    assert twice[1] - twice[0] == 3600.0


@pytest.mark.parametrize(
    ("column", "message"),
    [
        (["1.0", "inf"], "r.csv: line 3: time 'inf' is not finite"),
        (pd.Series([1.0, np.nan]), "r.csv: line 3: time 'nan' is not finite"),
        (
            ["2026-06-01T14:03:07Z", " yesterday "],
            "r.csv: line 3: malformed time 'yesterday' (expected seconds or ISO 8601, e.g. "
            "2026-06-01T14:03:07Z)",
        ),
    ],
)
def test_non_finite_and_malformed_times_name_the_line(column, message):
    with pytest.raises(InputError) as err:
        parse(column)
    assert str(err.value) == message


def test_the_result_does_not_alias_the_column():
    column = pd.Series([1.0, 2.0])
    out = parse(column)
    out[0] = 9.0
    assert column.tolist() == [1.0, 2.0]


def test_readings_tables_pass_the_zone_through():
    raw = pd.DataFrame(
        {"robot": ["0"], "time": ["2026-06-01T10:03:07"], "lat": ["45.5"], "lon": ["-73.1"]}
        | {"value": ["1.0"]}
    )
    assert to_arrays(raw, 1, "r.csv", TORONTO)["time"][0] == INSTANT
    with pytest.raises(InputError, match="r.csv: line 2: .* has no zone"):
        to_arrays(raw, 1, "r.csv")


def test_a_surveys_times_follow_the_rules_of_every_time_column():
    # Epoch stamps: the same seconds as parse_times gives.
    ns = pd.Series(["1531414004000000000", "1531414005000000000", "1531414006500000000"])
    np.testing.assert_array_equal(survey_times(ns), parse_times(ns, "f"))
    # ISO 8601 with a zone: the instants; without one: UTC wall time (order, differences).
    iso = pd.Series(["2026-06-01T14:00:01+02:00", "2026-06-01T12:00:00Z", "2026-06-01 12:00:03"])
    t = survey_times(iso)
    assert t[0] - t[1] == 1.0 and t[2] - t[1] == 3.0
    # Stamps counted from a start in ns are told by their step; a bad entry is NaN.
    rel = pd.Series([str(k * 10**9) for k in range(50)] + ["nope"])
    t = survey_times(rel)
    np.testing.assert_array_equal(t[:50], np.arange(50.0))
    assert np.isnan(t[50])

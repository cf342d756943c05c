"""Messy field logs (issue 5): each defect is cleaned and counted, or refused with one
line naming the file, the column and what would be valid."""

import numpy as np
import pandas as pd
import pytest
from tests.data.test_survey import write_log

from aslap.cli import main
from aslap.data.survey import load_survey
from aslap.errors import InputError


def track_log(path, n=80, extra=None):
    """A realistic track: 1 Hz fixes (ns timestamps) moving ~1 m/s along a lawnmower."""
    rng = np.random.default_rng(1)
    t = np.arange(n)
    east = (t % 20) * 1.0 * np.where((t // 20) % 2, -1, 1)
    north = (t // 20) * 8.0
    df = pd.DataFrame(
        {
            "%time": t * 1_000_000_000,
            "temp_c": 24 + rng.normal(0, 0.1, n),
            "ph": 10 + rng.normal(0, 0.05, n),
            "orp": 140 + rng.normal(0, 5, n),
            "latitude": 45.5437 + north / 111_200.0,
            "longitude": -73.1536 + east / 78_000.0,
        }
    )
    if extra:
        extra(df)
    df.to_csv(path, index=False)
    return df


def test_inf_and_nan_strings_are_dropped_and_counted(tmp_path):
    def damage(df):
        df["temp_c"] = df["temp_c"].astype(object)
        df.loc[4, "temp_c"] = "inf"
        df.loc[9, "temp_c"] = "NaN"
        df.loc[11, "temp_c"] = "-Infinity"

    track_log(tmp_path / "log.csv", extra=damage)
    s = load_survey(tmp_path / "log.csv")
    assert s.dropped == {"missing or non-numeric temp_c": 3}
    assert s.n_samples == 77 and np.isfinite(s.values.to_numpy()).all()


def test_a_column_mostly_not_numbers_is_an_error(tmp_path):
    def words(df):
        df["ph"] = df["ph"].astype(object)
        df.loc[: len(df) * 2 // 3, "ph"] = "offline"

    track_log(tmp_path / "log.csv", extra=words)
    with pytest.raises(InputError, match=r"column 'ph' is mostly not numbers \(54 of 80 rows\)"):
        load_survey(tmp_path / "log.csv")


def test_all_missing_and_constant_columns(tmp_path):
    track_log(tmp_path / "a.csv", extra=lambda df: df.__setitem__("orp", np.nan))
    with pytest.raises(InputError, match="column 'orp' has no numeric value"):
        load_survey(tmp_path / "a.csv")
    track_log(tmp_path / "c.csv", extra=lambda df: df.__setitem__("ph", 7.0))
    with pytest.raises(InputError, match="column 'ph' is constant"):
        load_survey(tmp_path / "c.csv")


def test_too_few_rows(tmp_path):
    track_log(tmp_path / "log.csv", n=8)
    with pytest.raises(InputError, match="only 8 usable rows; at least 10 are needed"):
        load_survey(tmp_path / "log.csv")


def test_duplicate_timestamps_are_dropped_and_disorder_is_repaired(tmp_path):
    ref = track_log(tmp_path / "ref.csv")
    shuffled = pd.concat([ref.iloc[40:], ref.iloc[:40], ref.iloc[[5, 6]]], ignore_index=True)
    shuffled.to_csv(tmp_path / "log.csv", index=False)
    s = load_survey(tmp_path / "log.csv")
    assert s.dropped == {"duplicate timestamp": 2}
    assert s.notes == {"rows out of time order, put back in order": 80}
    np.testing.assert_array_equal(s.column("orp"), ref["orp"].to_numpy())


def test_invalid_gps_fixes_are_dropped_and_counted(tmp_path):
    def damage(df):
        df.loc[10, ["latitude", "longitude"]] = 0.0  # no fix
        df.loc[20, "latitude"] = 95.0  # beyond ±90°
        df.loc[30, "longitude"] = -190.0

    track_log(tmp_path / "log.csv", extra=damage)
    s = load_survey(tmp_path / "log.csv")
    assert s.dropped == {"invalid GPS fix (beyond ±90°/±180° or at 0, 0)": 3}
    assert np.ptp(s.xy, axis=0).max() < 200  # no fix projected from the wrong place


def test_mostly_invalid_gps_suggests_naming_the_columns(tmp_path):
    def swap(df):  # longitude written into the latitude column and vice versa, lat < -90
        df["latitude"], df["longitude"] = df["longitude"] * 2, df["latitude"]

    track_log(tmp_path / "log.csv", extra=swap)
    with pytest.raises(InputError, match="80 of 80 GPS fixes are invalid.*--lat-column"):
        load_survey(tmp_path / "log.csv")


def test_a_gps_jump_is_dropped_and_counted(tmp_path):
    def jump(df):
        df.loc[33, "latitude"] += 0.01  # 1.1 km away for one fix, then back
        df.loc[60, "longitude"] -= 0.005

    ref = track_log(tmp_path / "ref.csv")
    track_log(tmp_path / "log.csv", extra=jump)
    s = load_survey(tmp_path / "log.csv")
    assert s.dropped == {"GPS jump (impossible speed)": 2}
    keep = np.setdiff1d(np.arange(80), [33, 60])
    np.testing.assert_allclose(s.xy, load_survey(tmp_path / "ref.csv").xy[keep], atol=1e-6)
    assert len(ref) == 80


def test_byte_order_mark_and_windows_line_endings(tmp_path):
    track_log(tmp_path / "plain.csv")
    text = (tmp_path / "plain.csv").read_text()
    (tmp_path / "bom.csv").write_bytes("\ufeff".encode() + text.encode())
    (tmp_path / "crlf.csv").write_bytes(text.replace("\n", "\r\n").encode())
    plain = load_survey(tmp_path / "plain.csv")
    for name in ("bom.csv", "crlf.csv"):
        s = load_survey(tmp_path / name)
        np.testing.assert_array_equal(s.xy, plain.xy)
        pd.testing.assert_frame_equal(s.values, plain.values)


def test_a_collinear_track_cannot_make_a_region(tmp_path, capsys):
    def line(df):
        df["latitude"] = 45.5437
        df["longitude"] = -73.1536 + np.arange(len(df)) / 78_000.0

    track_log(tmp_path / "log.csv", extra=line)
    code = main(["simulate", "--data", str(tmp_path / "log.csv"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error:") and err.count("\n") == 1
    # A straight track projects to a sliver: either no region or too few cells in it.
    assert "too collinear to outline a region" in err or "water cell(s) over a 79 m × 2 m" in err


def test_dropped_rows_are_reported_by_the_command(tmp_path, capsys):
    write_log(
        tmp_path / "log.csv",
        extra=lambda df: df.__setitem__("field.orp", df["field.orp"].where(df.index != 3)),
    )
    code = main(
        [
            "simulate",
            "--data",
            str(tmp_path / "log.csv"),
            "--horizon",
            "3",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert code == 0
    assert "note: dropped 1 row(s)" in capsys.readouterr().err

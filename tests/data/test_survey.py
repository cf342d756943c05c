import numpy as np
import pandas as pd
import pytest
from pyproj import Geod

from aslap.data.survey import load_survey
from aslap.data.synthetic import synthetic_survey
from aslap.errors import InputError


def write_log(path, n=60, prefix="field.", extra=None):
    rng = np.random.default_rng(0)
    df = pd.DataFrame(
        {
            "%time": np.arange(n) * 1e9,
            f"{prefix}temp_c": 24 + rng.normal(0, 0.1, n),
            f"{prefix}ph": 10 + rng.normal(0, 0.05, n),
            f"{prefix}orp": 140 + rng.normal(0, 5, n),
            f"{prefix}spcond_u": 75 + rng.normal(0, 0.1, n),
            f"{prefix}latitude": 45.5437 + rng.uniform(0, 0.0015, n),
            f"{prefix}longitude": -73.1536 + rng.uniform(0, 0.003, n),
        }
    )
    if extra:
        extra(df)
    df.to_csv(path, index=False)
    return df


@pytest.mark.parametrize("prefix", ["field.", ""])
def test_sonde_log_defaults_and_prefix(tmp_path, prefix):
    df = write_log(tmp_path / "log.csv", prefix=prefix)
    s = load_survey(tmp_path / "log.csv")
    assert s.observables == ("temp_c", "ph") and s.latent == "orp"
    assert s.crs == "EPSG:32618"  # UTM 18N for Quebec
    np.testing.assert_allclose(s.column("orp"), df[f"{prefix}orp"])
    # Names work with or without the prefix.
    s2 = load_survey(tmp_path / "log.csv", ("field.spcond_u", "temp_c", "ph"), "orp")
    assert s2.observables == ("spcond_u", "temp_c", "ph")


def test_projection_preserves_distances(tmp_path):
    df = write_log(tmp_path / "log.csv")
    s = load_survey(tmp_path / "log.csv")
    geod = Geod(ellps="WGS84")
    lat, lon = df["field.latitude"].to_numpy(), df["field.longitude"].to_numpy()
    k = len(lat) - 1
    _, _, d = geod.inv(np.full(k, lon[0]), np.full(k, lat[0]), lon[1:], lat[1:])
    d_xy = np.hypot(*(s.xy[1:] - s.xy[0]).T)
    # UTM's scale error near the zone's central meridian is below 0.1 %.
    np.testing.assert_allclose(d_xy, d, rtol=1e-3)


def test_missing_column_lists_columns(tmp_path):
    write_log(tmp_path / "log.csv")
    with pytest.raises(InputError, match=r"no column 'doc'.*columns are: %time, temp_c"):
        load_survey(tmp_path / "log.csv", ("temp_c",), "doc")


def test_rows_with_missing_values_are_dropped_and_counted(tmp_path):
    def damage(df):
        df.loc[3, "field.ph"] = np.nan
        df.loc[5, "field.orp"] = np.nan
        df["field.temp_c"] = df["field.temp_c"].astype(object)
        df.loc[7, "field.temp_c"] = "n/a"
        df.loc[8, "field.spcond_u"] = np.nan  # not chosen: row kept

    write_log(tmp_path / "log.csv", extra=damage)
    s = load_survey(tmp_path / "log.csv")
    assert s.n_samples == 57
    assert sum(s.dropped.values()) == 3
    assert s.dropped["missing or non-numeric ph"] == 1


def test_unreadable_empty_and_header_only_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_survey(tmp_path / "nope.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InputError, match="empty.csv: the file is empty"):
        load_survey(tmp_path / "empty.csv")
    (tmp_path / "h.csv").write_text("latitude,longitude,temp_c,ph,orp\n")
    with pytest.raises(InputError, match="h.csv: the file has a header but no rows"):
        load_survey(tmp_path / "h.csv")


def test_lat_lon_detection_and_naming(tmp_path):
    def rename(df):
        df.columns = [
            {"field.latitude": "gps_n", "field.longitude": "gps_e"}.get(c, c) for c in df.columns
        ]

    write_log(tmp_path / "log.csv", extra=rename)
    with pytest.raises(InputError, match="latitude column"):
        load_survey(tmp_path / "log.csv")
    s = load_survey(tmp_path / "log.csv", lat_column="gps_n", lon_column="gps_e")
    assert s.n_samples == 60


def test_lac_hertel_survey(lac_hertel_csv):
    s = load_survey(lac_hertel_csv)
    assert s.n_samples == 4514 and s.dropped == {}
    assert s.crs == "EPSG:32618"
    # The survey covers roughly 250 m × 190 m.
    assert 200 < np.ptp(s.xy[:, 0]) < 300 and 150 < np.ptp(s.xy[:, 1]) < 230
    assert np.corrcoef(s.column("temp_c"), s.column("ph"))[0, 1] < -0.9


def test_synthetic_is_seeded_and_correlated():
    a, b = synthetic_survey(4), synthetic_survey(4)
    np.testing.assert_array_equal(a.xy, b.xy)
    pd.testing.assert_frame_equal(a.values, b.values)
    c = synthetic_survey(5)
    assert not np.array_equal(a.column("z1")[:50], c.column("z1")[:50])
    # z2 is built from -0.8 u1 + 0.6 u2: strongly negatively correlated with z1.
    assert np.corrcoef(a.column("z1"), a.column("z2"))[0, 1] < -0.5
    with pytest.raises(InputError, match="columns are: z1, z2, z3, z4, phi"):
        synthetic_survey(0, ("z1", "temp"), "phi")

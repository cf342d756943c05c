"""A survey and a session whose sensors are named as sonde exports name them: every
output carries the true names, file names are slugs."""

from __future__ import annotations

import json

import pandas as pd
import rasterio
import xarray as xr

from aslap.cli import main
from aslap.field.store import open_session
from tests.conftest import renamed_synthetic_log

NAMES = ("Temp °C", "Cond µS/cm")
LATENT = "O₂ %"


def test_a_session_on_sonde_names(tmp_path, capsys):
    lat, lon = renamed_synthetic_log(tmp_path / "log.csv", NAMES, LATENT)
    model = tmp_path / "model"
    args = ["fit", "--data", str(tmp_path / "log.csv"), "--grid", "8x9", "--out", str(model)]
    assert main([*args, "--observables", ",".join(NAMES), "--latent", LATENT]) == 0
    start = f"{lat[len(lat) // 2]},{lon[len(lon) // 2]}"
    folder = tmp_path / "s"
    args = ["session", "new", "--model", str(model), "--team", "Temp °C:1,Cond µS/cm:1"]
    assert main([*args, "--start", start, "--start", start, "--out", str(folder)]) == 0
    for t in range(3):
        sess, _ = open_session(folder)
        plat, plon = sess.model.cell_degrees(sess.waypoints)
        readings = pd.DataFrame(
            {
                "robot": [0, 1],
                "time": [float(t)] * 2,
                "lat": plat,
                "lon": plon,
                "value": [20.0, 300.0],
            }
        )
        readings.to_csv(tmp_path / "r.csv", index=False)
        assert main(["session", "step", str(folder), "--readings", str(tmp_path / "r.csv")]) == 0
    maps = folder / "maps"
    assert sorted(p.name for p in maps.glob("*.tif")) == [
        f"{s}-{w}.tif" for s in ("cond-us-cm", "o2", "temp-c") for w in ("mean", "sd")
    ]
    with rasterio.open(maps / "temp-c-mean.tif") as src:
        assert src.descriptions[0] == "Temp °C mean"
    with xr.open_dataset(maps / "belief.nc") as ds:
        longs = {ds[v].attrs.get("long_name") for v in ds.data_vars}
        assert {"Temp °C mean", "Cond µS/cm variance", "O₂ % mean"} <= longs
    samples = json.loads((maps / "samples.geojson").read_text(encoding="utf-8"))["features"]
    assert {f["properties"]["sensor"] for f in samples} == set(NAMES)
    capsys.readouterr()
    assert main(["session", "status", str(folder), "--json"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert [r["sensor"] for r in status["robots"]] == list(NAMES) and status["latent"] == LATENT
    assert main(["report", str(folder)]) == 0
    page = (folder / "report.html").read_text(encoding="utf-8")
    assert "Temp °C" in page and "O₂ %" in page

"""The command line end to end, into temporary folders."""

from __future__ import annotations

import csv
import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aslap.cli import main

FAST = ["--grid", "12x14", "--horizon", "6"]


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (recursively) by relative path → content hash."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_simulate_writes_mission(tmp_path, capsys):
    code, out, err = run(
        ["simulate", *FAST, "--seed", "2", "--animate", "--out", tmp_path / "m"], capsys
    )
    assert code == 0, err
    doc = json.loads((tmp_path / "m" / "mission.json").read_text())
    assert doc["config"]["mission"]["horizon"] == 6
    assert doc["config"]["scenario"]["grid"] == [12, 14]
    assert doc["condition"] == "correlation"
    assert len(doc["mse"]) == 7
    assert [r["sensor"] for r in doc["robots"]] == ["z1", "z2"]
    for r in doc["robots"]:
        assert len(r["cells"]) == len(r["xy_m"]) == 7
    # --start center (the default): every robot starts on the same cell.
    assert len({tuple(r["xy_m"][0]) for r in doc["robots"]}) == 1
    from aslap.data.synthetic import CRS

    assert doc["world"]["crs"] == CRS and CRS.startswith("+proj=tmerc")
    assert (tmp_path / "m" / "mission.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    maps = sorted(p.name for p in (tmp_path / "m" / "maps").iterdir())
    assert maps == sorted(
        ["belief.nc", "samples.geojson", "tracks.geojson"]
        + [f"{q}-{w}.tif" for q in ("phi", "z1", "z2") for w in ("mean", "sd")]
    )
    assert "wrote" in out and "mission.gif" in out
    from PIL import Image

    with Image.open(tmp_path / "m" / "mission.gif") as im:  # --animate: every step's frame
        assert im.n_frames == len(doc["mse"])
        frames = []
        for k in (0, im.n_frames - 1):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB"), dtype=np.int64))
    assert np.abs(frames[0] - frames[1]).sum() > 0  # the belief and the team moved


def test_simulate_random_start_independent_three_sensors(tmp_path, capsys):
    code, _, err = run(
        [
            "simulate",
            *FAST,
            "--observables",
            "z1,z2,z3",
            "--latent",
            "phi",
            "--robots-per-sensor",
            "2",
            "--start",
            "random",
            "--no-correlation",
            "--out",
            tmp_path,
        ],
        capsys,
    )
    assert code == 0, err
    doc = json.loads((tmp_path / "mission.json").read_text())
    assert doc["condition"] == "independent"
    assert [r["sensor"] for r in doc["robots"]] == ["z1", "z1", "z2", "z2", "z3", "z3"]


def test_experiment_contract(tmp_path, capsys):
    out_dir = tmp_path / "exp"
    code, out, err = run(
        [
            "experiment",
            *FAST,
            "--trials",
            "3",
            "--workers",
            "1",
            "--latent",
            "z3",
            "--out",
            out_dir,
        ],
        capsys,
    )
    assert code == 0, err
    with open(out_dir / "mse.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["condition", "trial", "step", "mse"]
    assert len(rows) == 1 + 2 * 3 * 7
    assert {r[0] for r in rows[1:]} == {"correlation", "independent"}
    assert sorted({int(r[2]) for r in rows[1:]}) == list(range(7))
    summary = json.loads((out_dir / "summary.json").read_text())
    for cond in ("correlation", "independent"):
        assert {"median", "q25", "q75"} <= set(summary[cond])
        assert len(summary[cond]["median"]) == 7
    assert summary["oracle_floor"] > 0 and summary["runtime_s"] > 0
    assert summary["config"]["trials"] == 3
    assert summary["world"]["latent"] == "z3"
    assert (out_dir / "mse.png").stat().st_size > 1000
    assert "median MSE" in out


BAD = [
    (["simulate", "--horizon", "0"], "--horizon"),
    (["simulate", "--horizon", "-3"], "--horizon"),
    (["simulate", "--robots-per-sensor", "0"], "--robots-per-sensor"),
    (["experiment", "--trials", "0"], "--trials"),
    (["simulate", "--grid", "axb"], "ROWSxCOLS"),
    (["simulate", "--grid", "1x1"], "--grid"),
    (["simulate", "--grid", "3x3", "--cell-size", "10"], "not both"),
    (["simulate", "--cell-size", "-1"], "--cell-size"),
    (["simulate", "--observables", "z1,nope"], "columns are: z1"),
    (["simulate", "--latent", "z1"], "latent must not be an observable"),
    (["simulate", "--observables", "z1,z2", "--latent", "z2"], "also an observable"),
    (["simulate", "--planner", "paper", "--objective", "entropy"], "entropy"),
    (["simulate", "--objective", "total"], "not an option of planner 'lookahead'"),
    (["simulate", "--data", "/nonexistent/survey.csv"], "no such file"),
    (["simulate", "--bogus"], "--bogus"),
    (
        ["simulate", "--grid", "6x6", "--robots-per-sensor", "20"],
        "40 robots (S·N_s = 2·20) but only",
    ),
    (["simulate", "--team-update", "together"], "'simultaneous', 'sequential'"),
    (["simulate", "--propagation", "exact"], "'quadrature', 'monte-carlo'"),
    (["simulate", "--observables", "z1,z1"], "a column twice"),
    (["experiment", "--trials", "-2"], "--trials"),
    (["experiment", "--workers", "-1"], "--workers"),
    (["simulate", "--cell-size", "0"], "--cell-size"),
    (["simulate", "--planner", "astar"], "unknown planner 'astar'; valid: paper, info-gain"),
    (["simulate", "--planner", "lookahead", "--lookahead-depth", "0"], "--lookahead-depth"),
    (["simulate", "--planner", "lookahead", "--lookahead-depth", "9"], "at most 4"),
    (
        ["simulate", "--planner", "info-gain", "--objective", "total"],
        "--objective is not an option of planner 'info-gain'",
    ),
    (["simulate", "--planner", "paper", "--lookahead-depth", "2"], "planner 'paper'"),
    (["simulate", "--fit-split", "thirds"], "unknown fit split 'thirds'; valid: none, legs"),
    (["simulate", "--latent-samples", "-1"], "--latent-samples must be a whole number from 0"),
    (["simulate", "--horizon", "10", "--latent-samples", "11"], "to the horizon (10), got 11"),
    (["simulate", "--latent-samples", "2", "--latent-dwell", "0"], "--latent-dwell"),
    (["simulate", "--latent-samples", "2", "--latent-rule", "near"], "'plan', 'random'"),
    (["simulate", "--latent-samples", "2", "--discrepancy", "off"], "needs --discrepancy"),
    (["simulate", "--latent-samples", "2", "--budget", "500"], "with a budget yet"),
    (["simulate", "--online-kernels", "mle"], "'off', 'map'"),
]


@pytest.mark.parametrize(("argv", "needle"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_is_one_error_line_and_exit_2(tmp_path, capsys, argv, needle):
    code, _, err = run([*argv, "--out", tmp_path / "o"], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), err
    assert needle in lines[0]


def test_failing_command_leaves_earlier_results_untouched(tmp_path, capsys):
    out_dir = tmp_path / "exp"
    assert (
        run(["experiment", *FAST, "--trials", "2", "--workers", "1", "--out", out_dir], capsys)[0]
        == 0
    )
    before = snapshot(out_dir)
    bad_csv = tmp_path / "bad.csv"
    bad_csv.write_text("latitude,longitude,temp_c,ph,orp\n")
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("[mission]\nhorizn = 3\n")
    for argv in (
        ["experiment", "--trials", "0"],
        ["experiment", "--observables", "z9"],
        ["simulate", "--cell-size", "100000"],
        ["experiment", "--data", str(bad_csv)],
        ["experiment", "--config", str(bad_toml)],
        ["experiment", "--grid", "6x6", "--robots-per-sensor", "20", "--trials", "2"],
        ["simulate", "--team-update", "together"],
        ["experiment", "--planner", "astar"],
        ["experiment", "--planner", "lookahead", "--lookahead-depth", "0"],
        ["experiment", "--planner", "info-gain", "--objective", "epistemic"],
        ["experiment", "--data", str(small_survey(tmp_path)), "--fit-split", "halves"],
    ):
        code, _, _ = run([*argv, "--out", out_dir], capsys)
        assert code == 2
        assert snapshot(out_dir) == before


def small_survey(folder: Path, rows: int = 150) -> Path:
    """A small sonde-like log on a lawnmower track (enough to fit on, not to split)."""
    rng = __import__("numpy").random.default_rng(0)
    path = folder / "small.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["latitude", "longitude", "temp_c", "ph", "orp"])
        for i in range(rows):
            leg, k = divmod(i, 30)
            lat = 45.5 + (k if leg % 2 == 0 else 29 - k) * 2e-5
            lon = -73.2 + leg * 1.5e-4
            t = 20 + 2 * (leg / 5) + 0.1 * rng.standard_normal()
            ph = 7 + 0.3 * (k / 30) + 0.02 * rng.standard_normal()
            w.writerow([lat, lon, t, ph, 100 + 10 * t - 20 * ph + rng.standard_normal()])
    return path


def test_a_fit_split_that_leaves_too_few_samples_is_refused(tmp_path, capsys):
    code, _, err = run(
        [
            "simulate",
            "--data",
            small_survey(tmp_path),
            "--fit-split",
            "halves",
            "--out",
            tmp_path / "o",
        ],
        capsys,
    )
    assert code == 2
    assert "--fit-split halves leaves 75 of 150 samples" in err and "at least 100" in err


def test_out_that_is_a_file(tmp_path, capsys):
    f = tmp_path / "file.txt"
    f.write_text("keep me")
    code, _, err = run(["simulate", *FAST, "--out", f], capsys)
    assert code == 2 and "not a folder" in err
    assert f.read_text() == "keep me"


def test_console_script_prints_no_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "aslap", "simulate", "--horizon", "0", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error:") and "Traceback" not in proc.stderr


def test_lac_hertel_csv_end_to_end(tmp_path, capsys, lac_hertel_csv):
    code, out, err = run(
        ["simulate", "--data", lac_hertel_csv, "--horizon", "10", "--out", tmp_path], capsys
    )
    assert code == 0, err
    doc = json.loads((tmp_path / "mission.json").read_text())
    w = doc["world"]
    assert (
        w["crs"] == "EPSG:32618" and w["observables"] == ["temp_c", "ph"] and w["latent"] == "orp"
    )
    assert w["samples"] == 4514
    assert w["source_sha256"] == hashlib.sha256(Path(lac_hertel_csv).read_bytes()).hexdigest()
    # 25 cells on the long (≈250 m) side: ≈10 m cells.
    assert 9.0 < w["grid"]["cell_m"][0] < 11.0
    assert doc["mse"][-1] < doc["mse"][0]


def test_data_fetch_then_use_cache(tmp_path, capsys, monkeypatch, lac_hertel_csv, http_root):
    root, base = http_root
    (root / "lh.csv").write_bytes(lac_hertel_csv.read_bytes())
    monkeypatch.setenv("ASLAP_CACHE_DIR", str(tmp_path / "cache"))
    code, _, err = run(["simulate", "--data", "lac-hertel", "--out", tmp_path / "o"], capsys)
    assert code == 2 and "aslap data fetch lac-hertel" in err
    code, out, err = run(["data", "fetch", "lac-hertel", "--url", f"{base}/lh.csv"], capsys)
    assert code == 0, err
    (root / "lh.csv").unlink()  # from here on only the cache can serve it
    code, _, err = run(
        [
            "experiment",
            "--data",
            "lac-hertel",
            "--grid",
            "8x10",
            "--horizon",
            "3",
            "--trials",
            "2",
            "--workers",
            "1",
            "--observables",
            "temp_c,spcond_u",
            "--latent",
            "odo_m",
            "--out",
            tmp_path / "e",
        ],
        capsys,
    )
    assert code == 0, err
    summary = json.loads((tmp_path / "e" / "summary.json").read_text())
    assert summary["world"]["observables"] == ["temp_c", "spcond_u"]


def test_four_observables_run_with_the_default_propagation(tmp_path, capsys):
    code, _, err = run(
        ["simulate", *FAST, "--observables", "z1,z2,z3,z4", "--out", tmp_path], capsys
    )
    assert code == 0, err
    doc = json.loads((tmp_path / "mission.json").read_text())
    assert len(doc["robots"]) == 4 and doc["mse"][-1] < doc["mse"][0]


def test_unwritable_out_folder_is_refused(tmp_path, capsys, monkeypatch):
    """An existing folder the user may not write to (simulated: the tests may run as
    root, who can write anywhere)."""
    import aslap.io

    folder = tmp_path / "ro"
    folder.mkdir()
    real = aslap.io.os.access

    def access(path, mode):
        if Path(path) == folder and mode & aslap.io.os.W_OK:
            return False
        return real(path, mode)

    monkeypatch.setattr(aslap.io.os, "access", access)
    code, _, err = run(["simulate", *FAST, "--out", folder], capsys)
    assert code == 2 and "not writable" in err
    assert list(folder.iterdir()) == []


def test_ctrl_c_during_an_experiment_says_what_was_kept_and_how_to_resume(tmp_path):
    import signal
    import subprocess
    import sys

    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "aslap",
        "experiment",
        "--grid",
        "8x9",
        "--horizon",
        "150",
        "--trials",
        "4000",
        "--workers",
        "1",
        "--out",
        str(out),
    ]
    # Ctrl-C is SIGINT to the process. Restore its default disposition in the child: a
    # shell running tests in the background has it ignored, and children inherit that.
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        _interrupt_and_check(proc, out)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _interrupt_and_check(proc, out):
    import signal
    import time

    deadline = time.time() + 240
    while time.time() < deadline and not list(out.glob("units/*/trial-*.json")):
        time.sleep(0.2)
    assert list(out.glob("units/*/trial-*.json")), "no unit finished in time"
    assert proc.poll() is None, "the experiment ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    kept = len(list(out.glob("units/*/trial-*.json")))
    assert 0 < kept < 4000
    assert proc.returncode == 130
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert lines[-1] == (
        f"interrupted: {kept} of 4000 unit(s) are kept in {out}/units; run the same command "
        "again to resume from there"
    )
    assert "Traceback" not in err


@pytest.mark.parametrize(
    "argv",
    [["fly", "session"], ["boats", "--model", "m", "--team", "temp_c:1", "--start", "45.5,-74.0"]],
)
def test_the_live_commands_name_their_extra_when_pymavlink_is_missing(
    argv, tmp_path, capsys, monkeypatch
):
    """The quick start installs no pymavlink (the ``live`` extra): fly and boats say so
    in one line, exit 2, and write nothing."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "pymavlink" else real(name, *a),
    )
    monkeypatch.chdir(tmp_path)
    code = main(argv)
    _, err = capsys.readouterr()
    assert code == 2
    assert err.strip().splitlines() == [
        f"error: aslap {argv[0]} talks MAVLink through pymavlink, which is not installed: "
        "pip install 'aslap[live]'"
    ]
    assert list(tmp_path.iterdir()) == []


def test_simulate_records_its_latent_samples(tmp_path, capsys):
    """mission.json says when, where and by whom each latent sample was taken: the
    robot stands on that cell for the dwell."""
    argv = ["simulate", *FAST, "--latent-samples", "2", "--latent-dwell", "2"]
    code, _, err = run([*argv, "--out", tmp_path / "m"], capsys)
    assert code == 0, err
    doc = json.loads((tmp_path / "m" / "mission.json").read_text())
    assert doc["config"]["mission"]["discrepancy"] == "survey"
    assert len(doc["latent_samples"]) == 2
    for s in doc["latent_samples"]:
        cells = doc["robots"][s["robot"]]["cells"]
        assert cells[s["step"]] == cells[s["step"] + 1] == s["cell"]


def test_simulate_with_a_level_set_goal_maps_its_regions(tmp_path, capsys):
    """--goal below:0.3437: p raster and regions beside the other maps, the metrics at
    every step and the final areas in mission.json, and one line with the areas."""
    out = tmp_path / "m"
    code, text, err = run(
        ["simulate", "--goal", "below:0.3437", "--horizon", "5", "--out", out], capsys
    )
    assert code == 0, err
    maps = sorted(p.name for p in (out / "maps").iterdir())
    assert "p-below-0.3437.tif" in maps and "regions.geojson" in maps
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]  # no stage left
    doc = json.loads((out / "mission.json").read_text())
    goal = doc["goal"]
    assert goal["goal"] == "below:0.3437" and goal["raster"] == "p-below-0.3437.tif"
    assert sorted(goal["metrics"]) == ["brier", "misclassified_share", "uncertain_share"]
    assert all(len(v) == 6 for v in goal["metrics"].values())
    grid = doc["world"]["grid"]
    water = grid["water_cells"] * grid["cell_m"][0] * grid["cell_m"][1]
    areas = {k: r["area_m2"] for k, r in goal["regions"].items()}
    assert sum(areas.values()) == pytest.approx(water, rel=1e-12)
    regions = json.loads((out / "maps" / "regions.geojson").read_text())["features"]
    assert {f["properties"]["kind"]: f["properties"]["area_m2"] for f in regions} == areas
    line = next(x for x in text.splitlines() if x.startswith("goal below:0.3437"))
    for r in goal["regions"].values():
        assert f"{r['region']} {r['area_m2']:.0f} m²" in line


def test_simulate_with_a_max_goal_reports_where_and_how_high(tmp_path, capsys):
    """--goal max: extreme.geojson and p-extreme.tif, the estimate in mission.json and
    its place and interval on one line."""
    out = tmp_path / "m"
    code, text, err = run(["simulate", *FAST, "--goal", "max", "--out", out], capsys)
    assert code == 0, err
    assert {"extreme.geojson", "p-extreme.tif"} <= {p.name for p in (out / "maps").iterdir()}
    goal = json.loads((out / "mission.json").read_text())["goal"]
    assert sorted(goal["metrics"]) == ["location_error_m", "regret"]
    assert goal["joint"] and goal["credible_region"]["region_mass"] >= 0.9 - 1e-12
    assert goal["value"]["low"] <= goal["value"]["median"] <= goal["value"]["high"]
    line = next(x for x in text.splitlines() if x.startswith("goal max"))
    assert f"at cell {goal['location']['cell']}" in line and "90% interval" in line


def test_a_goal_on_a_latent_named_with_unit_symbols_names_its_files_by_value(tmp_path, capsys):
    """Only the VALUE goes into the p raster's name; the latent's name stays inside."""
    from tests.conftest import renamed_synthetic_log

    log = tmp_path / "log.csv"
    renamed_synthetic_log(log, ["Temp °C", "Cond µS/cm"], "ORP µV vs °ref")
    out = tmp_path / "m"
    argv = ["simulate", "--data", log, "--observables", "Temp °C,Cond µS/cm"]
    argv += ["--latent", "ORP µV vs °ref", "--grid", "8x9", "--horizon", "3"]
    code, _, err = run([*argv, "--goal", "above:-0.25", "--out", out], capsys)
    assert code == 0, err
    import rasterio

    with rasterio.open(out / "maps" / "p-above-m0.25.tif") as src:
        assert src.tags(1)["quantity"] == "ORP µV vs °ref"
        assert src.descriptions == ("P(ORP µV vs °ref > -0.25)",)
    regions = json.loads((out / "maps" / "regions.geojson").read_text(encoding="utf-8"))
    assert {f["properties"]["quantity"] for f in regions["features"]} == {"ORP µV vs °ref"}


def test_an_experiment_with_a_goal_maps_it_for_its_trial(tmp_path, capsys):
    """The representative trial's maps carry the goal's, and summary.json what they say."""
    out = tmp_path / "x"
    argv = ["experiment", "--grid", "8x9", "--horizon", "4", "--trials", "2", "--workers", "1"]
    code, text, err = run([*argv, "--goal", "below:0.3437", "--out", out], capsys)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    for cond in ("correlation", "independent"):
        names = {p.name for p in (out / "maps" / cond).iterdir()}
        assert {"p-below-0.3437.tif", "regions.geojson"} <= names
        est = summary["maps"]["goal"][cond]
        regions = json.loads((out / "maps" / cond / "regions.geojson").read_text())
        got = {f["properties"]["kind"]: f["properties"]["area_m2"] for f in regions["features"]}
        assert got == {k: r["area_m2"] for k, r in est["regions"].items()}
    assert text.count(f"maps of trial {summary['maps']['trial']}: below 0.3437") == 2

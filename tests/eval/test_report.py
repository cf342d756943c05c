"""aslap report (issue 11B): the figures carry the run's own numbers, the file is
self-contained, and bad input gets one error line, exit 2, and nothing written."""

import json
import re
import shutil

import numpy as np
import pytest
import xarray as xr

from aslap.cli import main
from aslap.eval.report import (
    frame_indices,
    map_figure,
    mse_figure,
    packed_figures,
    read_map,
    read_settings,
    unpack,
)
from aslap.field.report import session_figure
from aslap.report import write_report


def test_frame_indices_spread_evenly_and_keep_both_ends():
    assert frame_indices(5).tolist() == [0, 1, 2, 3, 4]
    idx = frame_indices(151, 51)
    assert idx.tolist() == list(range(0, 151, 3))  # 150 / 50 = 3 exactly
    idx = frame_indices(100, 7)
    assert idx[0] == 0 and idx[-1] == 99 and len(idx) == 7
    assert np.all(np.diff(idx) >= 16) and np.all(np.diff(idx) <= 17)


def test_error_figure_holds_each_settings_curves_band_and_floor(sweep_run):
    settings, top = read_settings(sweep_run)
    assert [s.name for s in settings] == ["planner-paper", "planner-info-gain"]
    fig = mse_figure(settings)
    medians = [t for t in fig.data if t.meta["kind"] == "median"]
    bands = [t for t in fig.data if t.meta["kind"] == "band"]
    assert [(t.meta["setting"], t.meta["condition"]) for t in medians] == [
        (s.name, c) for s in settings for c in ("correlation", "independent")
    ]
    for s in settings:
        own = json.loads((sweep_run / s.name / "summary.json").read_text())
        for cond in ("correlation", "independent"):
            (med,) = [
                t
                for t in medians
                if t.meta == {"kind": "median", "setting": s.name, "condition": cond}
            ]
            np.testing.assert_array_equal(med.y, own[cond]["median"])
            (band,) = [
                t for t in bands if t.meta["setting"] == s.name and t.meta["condition"] == cond
            ]
            np.testing.assert_array_equal(band.y, own[cond]["q75"] + own[cond]["q25"][::-1])
            assert np.all(np.asarray(own[cond]["q25"]) <= np.asarray(own[cond]["median"]))
    (floor,) = [t for t in fig.data if t.meta["kind"] == "floor"]  # one world, one floor
    assert floor.y == (settings[0].summary["oracle_floor"],) * 2


def test_map_figure_is_the_belief_nc_of_the_recorded_trial(experiment_run):
    summary = json.loads((experiment_run / "summary.json").read_text())
    nc = experiment_run / summary["maps"]["folder"] / "correlation" / "belief.nc"
    m = read_map(nc, "phi", "correlation")
    fig = map_figure(m, "phi", "t")
    at = frame_indices(13)
    assert [f.name for f in fig.frames] == [str(t) for t in at]
    with xr.open_dataset(nc, engine="scipy") as ds:
        truth = ds["phi_truth"].values[::-1]
        for f, t in zip(fig.frames, at, strict=True):
            mean, sd = f.data[0].z, f.data[1].z
            np.testing.assert_array_equal(mean, ds["phi_mean"].values[t][::-1].astype(np.float32))
            np.testing.assert_allclose(sd, np.sqrt(ds["phi_var"].values[t][::-1]), rtol=1e-6)
            # Each track ends where its robot is at that step.
            for r in range(2):
                tr = f.data[2 + r]
                assert tr.x[-1] == np.float32(ds["robot_x"].values[t, r])  # float32 as the maps
                assert len(tr.x) == t + 1
        np.testing.assert_array_equal(fig.data[0].z, truth.astype(np.float32))
    # Off the water nothing is drawn.
    assert np.isnan(fig.data[0].z[~np.isfinite(truth)]).all()
    tracks = [t for t in fig.data if t.meta["kind"] == "track"]
    assert len(tracks) == 3 * 2 and sum(bool(t.showlegend) for t in tracks) == 2


def test_session_figure_puts_each_waypoint_on_its_cell(session_run):
    from aslap.field.store import open_session

    session, _ = open_session(session_run)
    g = session.model.world.grid
    rows, cols = g.shape
    x = g.origin[0] + (np.arange(cols) + 0.5) * g.cell[0]
    y = g.origin[1] + (np.arange(rows) + 0.5) * g.cell[1]
    mean, sd = session.latent()
    fig = session_figure(session, x, y, g.to_image(mean), g.to_image(sd), "phi")
    wps = [t for t in fig.data if t.meta["kind"] == "waypoint" and t.meta["panel"] == 1]
    for t in wps:
        cell = session.waypoints[t.meta["robot"]]
        np.testing.assert_allclose([t.x[0], t.y[0]], g.centres[cell], atol=1e-6)
    tracks = [t for t in fig.data if t.meta["kind"] == "track" and t.meta["panel"] == 1]
    log = session.log
    for t in tracks:
        assert len(t.x) == 1 + int((log.robot == t.meta["robot"]).sum())  # start + readings
    # The heatmap is the session's belief, cell for cell.
    img = fig.data[0].z
    np.testing.assert_array_equal(img[g.rowcol[:, 0], g.rowcol[:, 1]], mean.astype(np.float32))


def test_report_is_one_file_that_asks_for_nothing_outside(sweep_run, tmp_path):
    from plotly.offline import get_plotlyjs

    path = write_report(sweep_run, tmp_path / "r.html")
    text = path.read_text(encoding="utf-8")
    assert not re.search(r"<script[^>]+src=", text) and "<link" not in text
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text)
    (lib,) = re.findall(r"<script type='application/x-gzip-base64' id='plotly-js'>([^<]+)<", text)
    assert unpack(lib) == get_plotlyjs()  # plotly.js itself, packed once
    figures = packed_figures(text)
    assert sorted(figures) == sorted(
        ["fig-mse", "fig-coverage", "fig-cells"] + [f"fig-map-{k}" for k in range(4)]
    )  # two settings × two conditions
    # The packed map carries one frame per step of the 12-step missions.
    assert [f["name"] for f in figures["fig-map-0"]["frames"]] == [str(t) for t in range(13)]
    settings, _ = read_settings(sweep_run)
    assert settings[0].summary["world"]["source_sha256"] in text
    assert write_report(sweep_run, tmp_path / "again.html").read_bytes() == path.read_bytes()


def _run(args, capsys):
    rc = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    return rc, err


def test_report_on_a_folder_without_results_is_an_error(tmp_path, capsys):
    rc, err = _run(["report", str(tmp_path)], capsys)
    assert rc == 2 and len(err) == 1 and "no aslap results" in err[0]
    assert list(tmp_path.iterdir()) == []
    rc, err = _run(["report", str(tmp_path / "absent")], capsys)
    assert rc == 2 and len(err) == 1 and err[0].startswith("error:")


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda t: t[: len(t) // 2], "not JSON"),
        (lambda t: "[1, 2]", "not a JSON object"),
        (
            lambda t: json.dumps({k: v for k, v in json.loads(t).items() if k != "oracle_floor"}),
            "lacks 'oracle_floor'",
        ),
        (lambda t: t.replace('"median": [', '"median": ["x", ', 1), "non-number"),
    ],
)
def test_a_damaged_summary_is_an_error_and_nothing_is_written(
    experiment_run, tmp_path, capsys, damage, message
):
    run = tmp_path / "run"
    shutil.copytree(experiment_run, run, ignore=shutil.ignore_patterns("units"))
    (run / "report.html").write_text("earlier report")
    summary = run / "summary.json"
    summary.write_text(damage(summary.read_text()))
    before = sorted(p.name for p in run.iterdir())
    rc, err = _run(["report", str(run)], capsys)
    assert rc == 2 and len(err) == 1 and "damaged summary.json" in err[0] and message in err[0]
    assert (run / "report.html").read_text() == "earlier report"
    assert sorted(p.name for p in run.iterdir()) == before


def test_maps_requested_of_a_run_without_them(experiment_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(experiment_run, run, ignore=shutil.ignore_patterns("units", "maps"))
    summary = json.loads((run / "summary.json").read_text())
    # The maps the summary records are gone: an error whatever --maps says (but none).
    rc, err = _run(["report", str(run)], capsys)
    assert rc == 2 and len(err) == 1 and "belief.nc: missing" in err[0]
    assert not (run / "report.html").exists()
    # A run from before aslap wrote maps records none: --maps require refuses it ...
    del summary["maps"]
    (run / "summary.json").write_text(json.dumps(summary))
    rc, err = _run(["report", str(run), "--maps", "require"], capsys)
    assert rc == 2 and len(err) == 1 and "no maps for setting(s) base" in err[0]
    assert not (run / "report.html").exists()
    # ... and the default reports it without them, saying so.
    assert main(["report", str(run)]) == 0
    assert "has no map for this setting" in (run / "report.html").read_text()
    assert main(["report", str(run), "--maps", "none", "--out", str(tmp_path / "x.html")]) == 0
    # No map figure on the page (read back as the page's loader reads it), the others there.
    figures = packed_figures((tmp_path / "x.html").read_text())
    assert "fig-mse" in figures and not [k for k in figures if k.startswith("fig-map")]


def test_a_run_from_before_calibration_and_maps_is_still_reported(experiment_run, tmp_path):
    run = tmp_path / "old"
    shutil.copytree(experiment_run, run, ignore=shutil.ignore_patterns("units", "maps"))
    doc = json.loads((run / "summary.json").read_text())
    for cond in ("correlation", "independent"):
        del doc[cond]["coverage95_median"], doc[cond]["distinct_cells_median"]
    del doc["maps"], doc["world"]["source_sha256"]
    (run / "summary.json").write_text(json.dumps(doc))
    assert main(["report", str(run)]) == 0
    text = (run / "report.html").read_text()
    figures = packed_figures(text)
    assert [t["meta"]["kind"] for t in figures["fig-coverage"]["data"]] == ["nominal"]
    assert figures["fig-cells"]["data"] == []
    assert "not recorded (older aslap)" in text and "has no map for this setting" in text
    medians = [t for t in figures["fig-mse"]["data"] if t["meta"]["kind"] == "median"]
    assert len(medians) == 2


@pytest.fixture(scope="module")
def goal_run(tmp_path_factory):
    """An experiment with a level-set goal, long enough to keep p's reliability at 25."""
    out = tmp_path_factory.mktemp("report") / "goal"
    args = ["experiment", "--grid", "8x9", "--workers", "1", "--trials", "3"]
    assert main([*args, "--horizon", "25", "--goal", "below:0.3437", "--out", str(out)]) == 0
    return out


def test_the_goal_section_carries_the_summarys_goal_curves_and_reliability(goal_run, tmp_path):
    """GOAL_SECTION: each metric's median and 25–75 % band per condition, as in
    summary.json; the reliability points and table of the last step kept; the maps'
    trial's areas."""
    from aslap.eval.report.goals import goal_figure, reliability_figure

    settings, _ = read_settings(goal_run)
    fig = goal_figure(settings)
    s = settings[0]
    for cond in s.conditions:
        goal = s.summary[cond]["goal"]
        for metric in ("misclassified_share", "uncertain_share", "brier"):
            (med,) = [
                t
                for t in fig.data
                if t.meta == {"kind": "goal-median", "metric": metric} | _who(s, cond)
            ]
            np.testing.assert_allclose(med.y, goal[metric]["median"])
            (band,) = [
                t
                for t in fig.data
                if t.meta == {"kind": "goal-band", "metric": metric} | _who(s, cond)
            ]
            n = len(goal[metric]["median"])
            np.testing.assert_allclose(band.y[:n], goal[metric]["q75"])
            np.testing.assert_allclose(band.y[n:], goal[metric]["q25"][::-1])
        (rel,) = [t for t in reliability_figure(settings).data if t.meta.get("condition") == cond]
        table = goal["reliability"]["25"]
        assert rel.meta["step"] == 25
        np.testing.assert_allclose(
            np.asarray(rel.x, dtype=float), [np.nan if v is None else v for v in table["mean_p"]]
        )
    page = write_report(goal_run, tmp_path / "r.html").read_text(encoding="utf-8")
    assert "<section id='goal'>" in page
    assert {"fig-goal", "fig-reliability"} <= set(packed_figures(page))
    est = s.summary["maps"]["goal"]["correlation"]["regions"]["in"]
    assert f"{est['region']} {est['area_m2']:.0f} m² ({est['cells']} cells)" in page
    cells = s.summary["correlation"]["goal"]["reliability"]["25"]["cells"]
    assert f"<td>0.9–1.0</td><td>{cells[-1]}</td>" in page


def _who(s, cond):
    return {"setting": s.name, "condition": cond}


def test_a_run_without_a_goal_has_no_goal_section(experiment_run, tmp_path):
    page = write_report(experiment_run, tmp_path / "r.html").read_text(encoding="utf-8")
    assert "id='goal'" not in page and "fig-goal" not in packed_figures(page)


def test_the_goal_figures_draw_in_a_browser(goal_run, tmp_path):
    """Chromium draws the goal's figures with every trace, logging no error and asking
    for nothing outside the file (skipped where no browser is; a failure in CI)."""
    import os

    from aslap.eval.report.browser import launch, unavailable

    why = unavailable()
    if why:
        if os.environ.get("CI"):
            pytest.fail(f"{why}; .ci/run must install it")
        pytest.skip(why)
    from playwright.sync_api import sync_playwright

    path = write_report(goal_run, tmp_path / "r.html")
    figures = packed_figures(path.read_text(encoding="utf-8"))
    with sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        errors, asked = [], []
        page.on("console", lambda m: m.type == "error" and errors.append(m.text))
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("request", lambda r: asked.append(r.url))
        page.goto(path.resolve().as_uri(), wait_until="load")
        page.wait_for_function("document.body.dataset.ready")
        assert page.evaluate("document.body.dataset.ready") == "yes", errors
        drawn = page.evaluate(
            """() => Object.fromEntries(['fig-goal', 'fig-reliability'].map(id =>
                [id, document.getElementById(id)._fullData.map(t => t.meta)]))"""
        )
        browser.close()
    assert not errors and all(u.startswith("file://") for u in asked)
    for fig in ("fig-goal", "fig-reliability"):
        assert drawn[fig] == [t["meta"] for t in figures[fig]["data"]]

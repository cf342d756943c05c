"""The report in a real browser (issue 11C): Debian's chromium driven by Playwright; and
(issue 16) names from a survey drawn as text, never as markup.

Outside CI a missing chromium (or Playwright) skips these tests with the reason; in CI
(``CI`` set) it is a failure, since .ci/run installs both.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from aslap.eval.report import frame_indices
from aslap.eval.report.browser import launch, unavailable
from aslap.report import write_report


@pytest.fixture(scope="module")
def browser():
    why = unavailable()
    if why:
        if os.environ.get("CI"):
            pytest.fail(f"{why}; .ci/run must install it")
        pytest.skip(why)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()


class Opened:
    """A page with the report loaded, what it logged and every request it made."""

    def __init__(self, browser, path: Path):
        self.page = browser.new_page(viewport={"width": 1400, "height": 1000})
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.goto(path.resolve().as_uri(), wait_until="load")
        self.page.wait_for_function("document.body.dataset.ready")  # the loader is done
        assert self.page.evaluate("document.body.dataset.ready") == "yes", self.errors

    def outside(self) -> list[str]:
        return [u for u in self.requests if not u.startswith("file://")]

    def figures(self) -> dict:
        """Per figure: its traces' meta and type, and what it drew."""
        return self.page.evaluate(
            """() => Object.fromEntries(
                Array.from(document.querySelectorAll('.js-plotly-plot')).map(g => [g.id, {
                    traces: g._fullData.map(t => ({type: t.type, meta: t.meta || null,
                                                   visible: t.visible})),
                    scatter: g.querySelectorAll('.scatterlayer .trace').length,
                    bars: g.querySelectorAll('.barlayer .trace').length,
                    heatmaps: g.querySelectorAll('.heatmaplayer .hm image').length,
                }]))"""
        )

    def trace_y(self, fig: str, index: int) -> list[float]:
        return self.page.evaluate(
            f"Array.from(document.getElementById('{fig}')._fullData[{index}].y)"
        )

    def map_mean_sum(self, fig: str) -> float:
        """The nan-sum of the belief-mean panel as drawn now."""
        return self.page.evaluate(
            f"""() => {{
                const z = document.getElementById('{fig}')._fullData[1].z;
                let s = 0;
                for (const row of z) for (const v of row) if (Number.isFinite(v)) s += v;
                return s;
            }}"""
        )

    def close(self):
        self.page.close()


@pytest.fixture(scope="module")
def sweep_report(sweep_run, tmp_path_factory):
    return write_report(sweep_run, tmp_path_factory.mktemp("html") / "sweep.html")


def test_sweep_report_renders_every_plot_offline(browser, sweep_run, sweep_report, tmp_path):
    page = Opened(browser, sweep_report)
    try:
        assert page.errors == []
        assert page.outside() == []
        assert page.requests == [sweep_report.resolve().as_uri()]  # the file, nothing else
        figs = page.figures()
        assert sorted(figs) == sorted(
            ["fig-mse", "fig-coverage", "fig-cells"] + [f"fig-map-{k}" for k in range(4)]
        )
        for fid, f in figs.items():  # every trace drawn
            n_scatter = sum(t["type"] == "scatter" for t in f["traces"])
            n_heat = sum(t["type"] == "heatmap" for t in f["traces"])
            n_bar = sum(t["type"] == "bar" for t in f["traces"])
            assert (f["scatter"], f["heatmaps"], f["bars"]) == (n_scatter, n_heat, n_bar), fid
        top = json.loads((sweep_run / "summary.json").read_text())
        expected = [(s["name"], c) for s in top["settings"] for c in ("correlation", "independent")]
        # Error and coverage: one trace per setting and condition, with the run's numbers.
        for fid, kind in (("fig-mse", "median"), ("fig-coverage", "coverage")):
            mine = [
                (k, t["meta"])
                for k, t in enumerate(figs[fid]["traces"])
                if t["meta"]["kind"] == kind
            ]
            assert [(m["setting"], m["condition"]) for _, m in mine] == expected
            for k, m in mine:
                (s,) = [s for s in top["settings"] if s["name"] == m["setting"]]
                key = "median" if kind == "median" else "coverage95_median"
                np.testing.assert_allclose(
                    page.trace_y(fid, k), s["summary"][m["condition"]][key], rtol=1e-12
                )
        assert [t["meta"]["condition"] for t in figs["fig-cells"]["traces"]] == [
            "correlation",
            "independent",
        ]
        # Maps: per panel one track per robot.
        for k in range(4):
            tracks = [
                t["meta"] for t in figs[f"fig-map-{k}"]["traces"] if t["meta"]["kind"] == "track"
            ]
            for panel in (1, 2, 3):
                assert sorted(m["robot"] for m in tracks if m["panel"] == panel) == [0, 1]
        page.page.screenshot(path=str(tmp_path / "sweep.png"), full_page=True)
        shot = (tmp_path / "sweep.png").read_bytes()
        assert shot[:8] == b"\x89PNG\r\n\x1a\n" and len(shot) > 50_000
    finally:
        page.close()


def test_dragging_the_slider_to_step_0_shows_that_steps_belief(
    browser, sweep_run, sweep_report, tmp_path
):
    import xarray as xr

    sm = json.loads((sweep_run / "planner-paper" / "summary.json").read_text())
    nc = sweep_run / sm["maps"]["folder"] / "correlation" / "belief.nc"
    with xr.open_dataset(nc, engine="scipy") as ds:
        means = ds["phi_mean"].values.astype(np.float32)
    at = frame_indices(len(means))
    page = Opened(browser, sweep_report)
    try:
        fig = "fig-map-0"
        assert page.map_mean_sum(fig) == pytest.approx(np.nansum(means[at[-1]]), rel=1e-5)
        rail = page.page.locator(f"#{fig} .slider-rail-touch-rect")
        rail.scroll_into_view_if_needed()
        box = rail.bounding_box()
        page.page.mouse.click(box["x"] + 2, box["y"] + box["height"] / 2)  # the rail's start
        page.page.wait_for_function(
            f"document.getElementById('{fig}').layout.sliders[0].active === 0"
        )
        page.page.wait_for_timeout(300)  # the animation's redraw
        assert page.map_mean_sum(fig) == pytest.approx(np.nansum(means[0]), rel=1e-5)
        assert np.nansum(means[0]) != pytest.approx(np.nansum(means[at[-1]]), rel=1e-3)
        texts = page.page.locator(f"#{fig} .slider-container text").all_text_contents()
        assert "step 0" in [t.strip() for t in texts]  # the slider's current value
        assert page.errors == [] and page.outside() == []
        page.page.screenshot(path=str(tmp_path / "step0.png"))
    finally:
        page.close()


def test_session_report_shows_the_live_map_tracks_and_waypoints(browser, session_run, tmp_path):
    path = write_report(session_run, tmp_path / "session.html")
    page = Opened(browser, path)
    try:
        assert page.errors == [] and page.outside() == []
        f = page.figures()["fig-session"]
        metas = [t["meta"] for t in f["traces"]]
        assert [m["layer"] for m in metas if m["kind"] == "map"] == ["mean", "sd"]
        for kind in ("track", "waypoint"):
            for panel in (1, 2):
                assert sorted(
                    m["robot"] for m in metas if m["kind"] == kind and m["panel"] == panel
                ) == [0, 1]
        assert f["heatmaps"] == 2 and f["scatter"] == 8
        page.page.screenshot(path=str(tmp_path / "session.png"), full_page=True)
        assert (tmp_path / "session.png").stat().st_size > 20_000
    finally:
        page.close()


HOVER_AT = """([fig, k]) => {
    // Where trace k's first water cell (a heatmap) or last point (a track) is on screen.
    const gd = document.getElementById(fig), t = gd._fullData[k], L = gd._fullLayout;
    let x, y;
    if (t.type === 'heatmap') {
        outer: for (let i = 0; i < t.z.length; i++) for (let j = 0; j < t.z[i].length; j++)
            if (Number.isFinite(t.z[i][j])) { x = t.x[j]; y = t.y[i]; break outer; }
    } else { x = t.x[t.x.length - 1]; y = t.y[t.y.length - 1]; }
    const box = gd.getBoundingClientRect();
    return [box.left + L.xaxis._offset + L.xaxis.l2p(x),
            box.top + L.yaxis._offset + L.yaxis.l2p(y)];
}"""


def test_names_from_a_survey_show_as_text_never_as_markup(browser, hostile_run, tmp_path):
    """Column names that are HTML (a link, an image with onerror, bold, %{x}) are drawn as
    those characters in the legend, the colour bar, the hover labels and the tables."""
    import xarray as xr

    from aslap.gis import units_of

    world = json.loads((hostile_run / "summary.json").read_text(encoding="utf-8"))["world"]
    observables, latent = world["observables"], world["latent"]
    assert any("<a href" in n for n in observables) and any("<img" in n for n in observables)
    with xr.open_dataset(hostile_run / "maps" / "correlation" / "belief.nc") as ds:
        team = ds["robot_sensor"].values.tolist()  # the true names, read back
    assert sorted(team) == sorted(observables)
    path = write_report(hostile_run, tmp_path / "hostile.html")
    page = Opened(browser, path)
    try:
        p = page.page
        assert page.errors == [] and page.outside() == []
        assert p.locator(".js-plotly-plot svg a").count() == 0  # plotly's <a href> is SVG
        assert p.locator(".js-plotly-plot tspan[style*='bold']").count() == 0
        assert p.locator("main a:not(.modebar-btn), header a").count() == 0
        assert p.locator("img").count() == 0
        assert p.evaluate("window.__pwned") is None
        fig = "#fig-map-0"
        assert p.locator(f"{fig} .legendtext").all_text_contents() == [
            f"robot {r} ({name})" for r, name in enumerate(team)
        ]
        unit = units_of(latent)
        assert p.locator(f"{fig} .cbtitle").all_text_contents() == [
            f"{latent} ({unit})",
            f"sd ({unit})",
        ]
        p.locator(fig).scroll_into_view_if_needed()
        hovers = []
        shown = f"document.querySelectorAll('{fig} .hoverlayer .hovertext').length"
        for k in (0, 3):  # the truth panel, robot 0's track on it
            p.mouse.move(0, 0)
            p.wait_for_function(f"{shown} === 0")
            x, y = p.evaluate(HOVER_AT, [fig[1:], k])
            p.mouse.move(x, y)
            p.wait_for_function(f"{shown} > 0")
            hovers += p.locator(f"{fig} .hoverlayer .hovertext").all_text_contents()
            assert p.locator(f"{fig} .hoverlayer a").count() == 0
        assert f"{latent} truth" in hovers[0] and hovers[0].endswith(f" {unit}")
        assert hovers[1].startswith(f"robot 0 ({team[0]})")
        cell = p.locator("td", has_text=f"{', '.join(observables)} → {latent}")
        assert cell.count() == 1 and cell.is_visible()
    finally:
        page.close()

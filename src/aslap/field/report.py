"""The report of a field session: its live belief (φ̂ as it is mapped: with g's error δ
corrected by the latent readings, where the session models it), tracks, readings, latent
readings and next waypoints; with a goal (``session new --goal``), its map: a level
set's p and the areas confidently in, out and uncertain, or the probability that each
cell holds the extreme, with its estimate, credible region and value interval."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from aslap.eval.report.figures import (
    PALETTE,
    TEMPLATE,
    as_text,
    colour_axes,
    heatmap,
    metric_axes,
    track_trace,
)
from aslap.eval.report.page import Section, figure_html, grid_table, kv_table, render
from aslap.field.folder import open_session
from aslap.field.goal_report import goal_section
from aslap.gis import units_of
from aslap.version import __version__


def session_report(folder: Path) -> str:
    """The HTML report of the field session in ``folder``: its live map."""
    session, _ = open_session(folder)
    world = session.model.world
    g = world.grid
    mean, sd = session.latent()
    x, y = g.axes()
    fig = session_figure(session, x, y, g.to_image(mean), g.to_image(sd), world.latent)
    status = session.status()
    title = f"aslap session: {folder.resolve().name}"
    return render(
        title,
        f"step {status['step']}, {len(status['robots'])} robots, report by aslap {__version__}",
        _sections(session, status, fig),
    )


def _robot_rows(status: dict) -> list[list]:
    """One table row per robot: its readings, position and next waypoint (with a
    budget: its budget left and its way home)."""
    return [
        [
            r["robot"],
            r["sensor"],
            r["readings"],
            f"{r['position']['lat']:.6f}",
            f"{r['position']['lon']:.6f}",
            f"{r['waypoint']['lat']:.6f}",
            f"{r['waypoint']['lon']:.6f}",
            f"{r['waypoint']['expected_gain']:.3g}",
            *_budget_cells(r.get("budget")),
        ]
        for r in status["robots"]
    ]


def _budget_cells(b: dict | None) -> list[str]:
    """A boat's budget left and its distance home (and state), as table cells."""
    if b is None:
        return []
    left = "—" if b["budget_m"] is None else f"{b['budget_left_m']:.0f} of {b['budget_m']:.0f} m"
    state = (
        " (home for good)" if b["home_for_good"] else " (heading home)" if b["heading_home"] else ""
    )
    return [left, f"{b['home_m']:.0f} m{state}"]


def _reading_rows(session) -> list[list]:
    """The 20 latest readings, as table rows."""
    log = session.log
    recent = log.sort_values("time", kind="stable").tail(20)
    return [
        [
            int(r.robot),
            session.robot_sensor(int(r.robot)),
            int(r.step),
            f"{r.time:.1f}",
            f"{r.lat:.6f}",
            f"{r.lon:.6f}",
            f"{r.value:.4g} {units_of(session.robot_sensor(int(r.robot)))}",
        ]
        for r in recent.itertuples()
    ]


def _latent_section(session, status: dict) -> Section:
    """The latent readings taken, and where the next would pay most."""
    world = session.model.world
    unit = units_of(world.latent)
    log = session.latent_log
    rows = [
        [int(r.robot), int(r.step), f"{r.time:.1f}", f"{r.lat:.6f}", f"{r.lon:.6f}"]
        + [f"{r.value:.4g} {unit}"]
        for r in log.itertuples()
    ]
    sample = status["latent_sample"]
    where = "cell" if sample["at"] == "position" else "next waypoint"
    best = (
        f"<p class='note'>The next latent sample would pay most at {sample['lat']:.6f}, "
        f"{sample['lon']:.6f} (robot {sample['robot']}'s {where}): it would cut φ̂'s "
        f"variance by {100 * sample['share']:.3g} % of δ's.</p>"
    )
    table = (
        grid_table(["robot", "step", "time (s)", "lat", "lon", html.escape(world.latent)], rows)
        if rows
        else "<p class='note'>No latent readings yet.</p>"
    )
    return Section("Latent readings", "latent", [best, table])


def _refit_section(session, status: dict) -> Section:
    """Online kernels: every refit of a field, from what to what."""
    world = session.model.world
    rows = []
    for r in status["refits"]:
        name = world.observables[r["field"]]
        sc = world.scalers[name]
        b, a = r["before"], r["after"]
        rows.append(
            [
                r["step"],
                html.escape(name),
                r["readings"],
                f"{r['pvalue']:.3g}",
                f"{sc.inverse(b['mean']):.4g} → {sc.inverse(a['mean']):.4g}",
                f"{b['length_scale']:.0f} → {a['length_scale']:.0f}",
                f"{np.sqrt(sc.inverse_variance(b['amplitude'])):.3g} → "
                f"{np.sqrt(sc.inverse_variance(a['amplitude'])):.3g}",
                f"{r['seconds']:.2f}",
            ]
        )
    body = (
        grid_table(
            ["batch", "field", "readings", "p", "mean", "length scale (m)", "sd", "seconds"],
            rows,
        )
        if rows
        else "<p class='note'>No refit yet: the readings agree with the survey's kernels.</p>"
    )
    return Section("Online kernels", "refits", [body])


def _sections(session, status: dict, fig) -> list[Section]:
    """The page's sections: the live map, the robots, the latest readings, the latent
    readings (with δ), the session."""
    world = session.model.world
    g = world.grid
    rows, cols = g.shape
    unit = units_of(world.latent)
    robots, readings = _robot_rows(status), _reading_rows(session)
    latent = [_latent_section(session, status)] if status["latent_sample"] is not None else []
    goal = [] if session.goal.is_map else [goal_section(session, status["goal"])]
    latent_count = f", {status['latent_readings']} latent readings" if latent else ""
    return [
        Section(
            "Live map",
            "map",
            [
                f"<p class='note'>φ̂ after step {status['step']} ({status['readings']} "
                f"readings{latent_count}): "
                f"mean sd {status['latent_sd_mean']:.4g} {html.escape(unit)}, largest "
                f"{status['latent_sd_max']:.4g}. Lines are the robots' tracks through their "
                "readings; stars their next waypoints.</p>",
                figure_html(fig, "fig-session"),
            ],
        ),
        Section(
            "Robots and next waypoints",
            "robots",
            [
                grid_table(
                    [
                        "robot",
                        "sensor",
                        "readings",
                        "lat",
                        "lon",
                        "next lat",
                        "next lon",
                        f"expected gain ({unit})²",
                        *(["budget left", "way home"] if session.budget_m is not None else []),
                    ],
                    robots,
                )
            ],
        ),
        Section(
            "Latest readings",
            "readings",
            [
                grid_table(["robot", "sensor", "step", "time (s)", "lat", "lon", "value"], readings)
                if readings
                else "<p class='note'>No readings yet.</p>"
            ],
        ),
        *goal,
        *latent,
        *([_refit_section(session, status)] if status["online_kernels"] == "map" else []),
        Section(
            "Session",
            "session",
            [
                kv_table(
                    [
                        ("model data source", world.survey.source),
                        ("CRS", world.survey.crs),
                        ("grid (rows × cols)", f"{rows} × {cols}"),
                        ("water cells", g.n_cells),
                        ("planner", session.config.planner),
                        ("goal", session.goal.text),
                        ("planned for", session.config.plan_for),
                        ("g's error δ", session.config.discrepancy),
                        ("online kernels", session.config.online_kernels),
                        ("seed", session.seed),
                        ("aslap", __version__),
                    ]
                )
            ],
        ),
    ]


def session_figure(session, x, y, mean_img, sd_img, latent: str):
    """The session's φ̂ mean and sd with tracks, readings and next waypoints."""
    model = session.model
    fig = make_subplots(
        rows=1, cols=2, subplot_titles=("belief mean", "belief sd"), horizontal_spacing=0.06
    )
    for panel, (img, what, axis) in enumerate(
        ((mean_img, "mean", "coloraxis"), (sd_img, "sd", "coloraxis2")), start=1
    ):
        fig.add_trace(heatmap(x, y, img, axis, latent, what), 1, panel)
    wlat, wlon = model.cell_degrees(session.waypoints)
    wx, wy = model.to_metres(wlat, wlon)
    tracks = session.tracks()
    for panel in (1, 2):
        for r, track in enumerate(tracks):
            name = session.robot_sensor(r)
            tx, ty = model.to_metres(track["lat"], track["lon"])
            values, times = track["value"], track["time"]
            colour = PALETTE[r % len(PALETTE)]
            hover = (
                f"robot {r}: {as_text(name)} %{{customdata[0]:.4g}} {as_text(units_of(name))}"
                "<br>time %{customdata[1]:.0f} s<extra></extra>"
            )
            trace = track_trace(
                r,
                f"robot {r} ({as_text(name)})",
                tx,
                ty,
                panel,
                {"size": 6},
                hover,
                customdata=np.c_[values, times],
            )
            fig.add_trace(trace, 1, panel)
            fig.add_trace(
                go.Scatter(
                    x=[wx[r]],
                    y=[wy[r]],
                    mode="markers",
                    marker={
                        "symbol": "star",
                        "size": 16,
                        "color": colour,
                        "line": {"color": "white", "width": 1},
                    },
                    name=f"robot {r} next waypoint",
                    legendgroup=f"robot-{r}",
                    showlegend=panel == 1,
                    hovertemplate=f"robot {r} next waypoint<br>{wlat[r]:.6f}, {wlon[r]:.6f}"
                    "<extra></extra>",
                    meta={"kind": "waypoint", "robot": r, "panel": panel},
                ),
                1,
                panel,
            )
    if session.models_discrepancy and session.n_latent:
        log = session.latent_log
        lx, ly = model.to_metres(log["lat"].to_numpy(), log["lon"].to_numpy())
        for panel in (1, 2):
            fig.add_trace(
                go.Scatter(
                    x=lx,
                    y=ly,
                    mode="markers",
                    marker={"symbol": "diamond", "size": 11, "color": "black"},
                    name="latent readings",
                    legendgroup="latent",
                    showlegend=panel == 1,
                    customdata=log["value"].to_numpy(),
                    hovertemplate=f"latent reading: {as_text(latent)} %{{customdata:.4g}} "
                    f"{as_text(units_of(latent))}<extra></extra>",
                    meta={"kind": "latent", "panel": panel},
                ),
                1,
                panel,
            )
    fig.update_layout(
        template=TEMPLATE,
        height=500,
        margin={"l": 50, "r": 20, "t": 40, "b": 40},
        **colour_axes(latent, 0.46, 0.7),
        legend={"orientation": "h", "y": -0.12},
    )
    metric_axes(fig, 2, y_labels_everywhere=True)
    return fig

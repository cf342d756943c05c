"""The report of a field session: its live belief, tracks, readings and next waypoints."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from aslap import __version__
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
from aslap.gis import units_of


def session_report(folder: Path) -> str:
    """The HTML report of the field session in ``folder``: its live map."""
    from aslap.field.store import open_session

    session, _ = open_session(folder)
    world = session.model.world
    latent = world.latent
    unit = units_of(latent)
    g = world.grid
    mean, sd = session.latent()
    rows, cols = g.shape
    x = g.origin[0] + (np.arange(cols) + 0.5) * g.cell[0]
    y = g.origin[1] + (np.arange(rows) + 0.5) * g.cell[1]
    fig = session_figure(session, x, y, g.to_image(mean), g.to_image(sd), latent)
    status = session.status()
    robots = [
        [
            r["robot"],
            r["sensor"],
            r["readings"],
            f"{r['position']['lat']:.6f}",
            f"{r['position']['lon']:.6f}",
            f"{r['waypoint']['lat']:.6f}",
            f"{r['waypoint']['lon']:.6f}",
            f"{r['waypoint']['expected_gain']:.3g}",
        ]
        for r in status["robots"]
    ]
    log = session.log
    recent = log.sort_values("time", kind="stable").tail(20)
    readings = [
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
    sections = [
        Section(
            "Live map",
            "map",
            [
                f"<p class='note'>φ̂ after step {status['step']} ({status['readings']} readings): "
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
                        ("seed", session.seed),
                        ("aslap", __version__),
                    ]
                )
            ],
        ),
    ]
    title = f"aslap session: {folder.resolve().name}"
    return render(
        title,
        f"step {status['step']}, {len(robots)} robots, report by aslap {__version__}",
        sections,
    )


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
    log = session.log
    slat, slon = model.cell_degrees(session.start_cells)
    wlat, wlon = model.cell_degrees(session.waypoints)
    wx, wy = model.to_metres(wlat, wlon)
    for panel in (1, 2):
        for r in range(session.team.n_robots):
            name = session.robot_sensor(r)
            mine = log[log["robot"] == r].sort_values("time", kind="stable")
            tx, ty = model.to_metres(
                np.r_[slat[r], mine["lat"].to_numpy()], np.r_[slon[r], mine["lon"].to_numpy()]
            )
            values = np.r_[np.nan, mine["value"].to_numpy()]
            times = np.r_[np.nan, mine["time"].to_numpy()]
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
    fig.update_layout(
        template=TEMPLATE,
        height=500,
        margin={"l": 50, "r": 20, "t": 40, "b": 40},
        **colour_axes(latent, 0.46, 0.7),
        legend={"orientation": "h", "y": -0.12},
    )
    metric_axes(fig, 2, y_labels_everywhere=True)
    return fig

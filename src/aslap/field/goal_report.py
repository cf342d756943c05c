"""The goal's part of a session's report (:mod:`aslap.field.report`): a level set's p
and the water confidently in, out and uncertain, or the probability that each cell holds
the extreme, with its estimate, 90 % credible region and value interval, on one map with
the robots' tracks."""

from __future__ import annotations

import html

import numpy as np
import plotly.graph_objects as go

from aslap.eval.report.figures import PALETTE, TEMPLATE, as_text, metric_axes, track_trace
from aslap.eval.report.page import Section, figure_html, grid_table, kv_table


def _area(m2: float) -> str:
    return f"{m2:,.0f}".replace(",", " ")


def goal_section(session, st: dict) -> Section:
    """The goal's map (p of a level set, or the probability that each cell holds the
    extreme) with the robots' tracks, and what it says: a level set's areas, or an
    extreme's estimate, credible region and value interval (``st``: the status's
    ``goal``, :meth:`SessionGoal.status`)."""
    now, latent = session.goal_now(), session.model.world.latent
    planned = "" if st["plan_for"] == "goal" else " The boats are planned as for the map."
    if "areas_m2" in st:
        p, what = now.probability, f"P({latent} {st['kind']} {st['value']:g})"
        body, at = _level_parts(st, latent, planned), None
    else:
        p, what = now.extreme["probability"], f"P(the {st['kind']} is here)"
        body, at = _extreme_parts(st, latent, planned), st["extreme"]["cell"]
    fig = goal_figure(session, p, what, at)
    return Section(f"Goal: {st['goal']}", "goal", [*body, figure_html(fig, "fig-goal")])


def _area(m2: float) -> str:
    return f"{m2:,.0f}".replace(",", " ")


def _level_parts(st: dict, latent: str, planned: str) -> list[str]:
    """A level set's note and its table of regions: p's range and the area of each."""
    unit, names, areas = html.escape(st["units"]), st["regions"], st["areas_m2"]
    ranges = {"in": "0.95 to 1", "out": "0 to 0.05", "uncertain": "0.05 to 0.95"}
    rows = [
        [html.escape(names[k]) + ("" if k == "uncertain" else f" {unit}"), ranges[k]]
        + [_area(areas[k])]
        for k in ("in", "out", "uncertain")
    ]
    return [
        f"<p class='note'>Where φ̂ puts {html.escape(latent)} {st['kind']} {st['value']:g} "
        f"{unit}: p, the probability of it at each cell, and the water confidently "
        f"{st['kind']} it (p ≥ 0.95), confidently not (p ≤ 0.05) and still uncertain, of "
        f"{_area(st['water_m2'])} m² of water.{planned}</p>",
        grid_table(["region", "p", "area (m²)"], rows),
    ]


def _extreme_parts(st: dict, latent: str, planned: str) -> list[str]:
    """An extreme's note and its table: the estimate, the credible region, the value."""
    e, unit, kind = st["extreme"], html.escape(st["units"]), st["kind"]
    share = f"{100 * e['mass']:.0f} %"
    where = "highest" if kind == "max" else "lowest"
    rows = [
        ("estimated at (lat, lon)", f"{e['lat']:.6f}, {e['lon']:.6f} (cell {e['cell']})"),
        ("φ̂ there", f"{e['mean']:.4g} ± {e['sd']:.3g} {unit}"),
        (f"{share} credible region", f"{_area(e['region_m2'])} m² ({e['region_cells']} cells)"),
        (f"the {kind} ({share} interval)", f"{e['value_low']:.4g} to {e['value_high']:.4g} {unit}"),
        ("most probable cell", f"{e['mode_cell']} (p {e['mode_probability']:.3g})"),
    ]
    return [
        f"<p class='note'>Where {html.escape(latent)} is {where}: the probability that each "
        f"cell holds the {kind}, from {e['draws']} joint draws of φ; the cross marks the "
        f"estimate, where φ̂'s mean is {where}.{planned}</p>",
        kv_table(rows),
    ]


def goal_figure(session, p, what: str, at: int | None = None):
    """One map of the goal's probability ``p`` (n,) from 0 to 1, with the robots'
    tracks and next waypoints; ``at``: an extreme's estimated cell, marked."""
    model, g = session.model, session.model.world.grid
    x, y = g.axes()
    fig = go.Figure(
        go.Heatmap(
            x=x,
            y=y,
            z=g.to_image(np.asarray(p, dtype=np.float64)),
            zmin=0.0,
            zmax=1.0,
            colorscale="RdBu_r",
            colorbar={"title": {"text": as_text(what)}, "thickness": 12},
            hovertemplate=f"x %{{x:.0f}} m<br>y %{{y:.0f}} m<br>{as_text(what)} %{{z:.3f}}"
            "<extra></extra>",
            meta={"kind": "map", "layer": "goal"},
        )
    )
    wlat, wlon = model.cell_degrees(session.waypoints)
    wx, wy = model.to_metres(wlat, wlon)
    for r, track in enumerate(session.tracks()):
        tx, ty = model.to_metres(track["lat"], track["lon"])
        label = f"robot {r} ({as_text(session.robot_sensor(r))})"
        fig.add_trace(track_trace(r, label, tx, ty, 1, {"size": 6}, f"{label}<extra></extra>"))
        fig.add_trace(
            go.Scatter(
                x=[wx[r]],
                y=[wy[r]],
                mode="markers",
                marker={"symbol": "star", "size": 16, "color": PALETTE[r % len(PALETTE)]},
                name=f"robot {r} next waypoint",
                legendgroup=f"robot-{r}",
                showlegend=False,
                meta={"kind": "waypoint", "robot": r, "panel": 1},
            )
        )
    if at is not None:
        ex, ey = g.centres[at]
        fig.add_trace(
            go.Scatter(
                x=[ex],
                y=[ey],
                mode="markers",
                marker={"symbol": "x", "size": 14, "color": "black"},
                name="estimate",
                hovertemplate="estimate<extra></extra>",
                meta={"kind": "estimate", "cell": int(at)},
            )
        )
    margin = {"l": 50, "r": 20, "t": 30, "b": 40}
    legend = {"orientation": "h", "y": -0.12}
    fig.update_layout(template=TEMPLATE, height=500, margin=margin, legend=legend)
    metric_axes(fig, 1, y_labels_everywhere=True)
    return fig

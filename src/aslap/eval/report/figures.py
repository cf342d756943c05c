"""The experiment's figures (plotly): error curves with their bands and the oracle floor,
coverage over steps, distinct cells, and a setting's map with its step slider. Every
trace carries ``meta`` saying what it is, so tests and scripts can find it.

Names people chose (columns, sensors, settings, conditions) reach plotly's text only
through :func:`as_text`; ``meta`` keeps them as they are."""

from __future__ import annotations

import html
import math

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from aslap.eval.report.runs import MapData, Setting
from aslap.gis import units_of

MAX_FRAMES = 51  # slider positions of a map: enough to follow a mission, small to mail


TEMPLATE = "plotly_white"


PALETTE = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#9467bd",
    "#ff7f0e",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#7f7f7f",
    "#bcbd22",
)


DASHES = ("solid", "dash", "dot", "dashdot")


def band(steps: np.ndarray, q25, q75, tint: str, group: str, label: str, meta: dict) -> go.Scatter:
    """A curve's 25–75 % band over ``steps``, tinted ``tint``, in legend group ``group``."""
    return go.Scatter(
        x=np.r_[steps, steps[::-1]],
        y=np.r_[q75, np.asarray(q25)[::-1]],
        fill="toself",
        fillcolor=rgba(tint, 0.15),
        line={"width": 0},
        hoverinfo="skip",
        showlegend=False,
        legendgroup=group,
        name=f"{label} 25–75 %",
        meta=meta,
    )


def reference_line(x: list[float], y: list[float], name: str, kind: str) -> go.Scatter:
    """A dotted black line to read a figure against (a nominal level, the diagonal),
    ``meta.kind`` = ``kind``."""
    return go.Scatter(
        x=x,
        y=y,
        mode="lines",
        line={"color": "black", "dash": "dot", "width": 1.5},
        name=name,
        hoverinfo="skip",
        meta={"kind": kind},
    )


def as_text(name) -> str:
    """A person's string as plotly text. plotly draws a subset of HTML (``<a href>``,
    ``<b>``, ``<br>``…) in trace names, titles, tick labels and hover labels, and reads
    ``%{…}`` in hover templates; so ``&``, ``<``, ``>`` and ``%`` go as the entities its
    text decoder turns back into those characters (``&amp;``, ``&lt;``, ``&gt;``,
    ``&#37;``: it knows no ``&quot;``, and quotes need none outside a tag)."""
    return html.escape(str(name), quote=False).replace("%", "&#37;")


def rgba(hex_colour: str, alpha: float) -> str:
    """A ``#rrggbb`` colour with opacity ``alpha``, as CSS ``rgba(…)`` (the bands)."""
    r, g, b = (int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r},{g},{b},{alpha})"


def _curve_label(s: Setting, cond: str, many: bool) -> str:
    """The legend's text of a curve (escaped, :func:`as_text`)."""
    return as_text(f"{s.name} · {cond}" if many else cond)


def mse_figure(settings: list[Setting]):
    """MSE median per setting and condition, its 25–75 % band, the oracle floor."""
    fig = go.Figure()
    many = len(settings) > 1
    for i, s in enumerate(settings):
        for j, cond in enumerate(s.conditions):
            c = s.summary[cond]
            steps = np.arange(len(c["median"]))
            label = _curve_label(s, cond, many)
            group = f"{s.name}/{cond}"
            tint = PALETTE[(i if many else j) % len(PALETTE)]
            fig.add_trace(
                band(
                    steps,
                    c["q25"],
                    c["q75"],
                    tint,
                    group,
                    label,
                    {"kind": "band", "setting": s.name, "condition": cond},
                )
            )
            fig.add_trace(
                go.Scatter(
                    x=steps,
                    y=np.asarray(c["median"], dtype=np.float64),
                    mode="lines",
                    line={"color": tint, "dash": DASHES[j % len(DASHES)] if many else "solid"},
                    name=label,
                    legendgroup=group,
                    hovertemplate=f"{label}<br>step %{{x}}<br>median MSE %{{y:.4g}}<extra></extra>",
                    meta={"kind": "median", "setting": s.name, "condition": cond},
                )
            )
    floors: dict[float, list[Setting]] = {}  # settings on one world share one floor
    for s in settings:
        floors.setdefault(float(s.summary["oracle_floor"]), []).append(s)
    horizon = max(len(s.summary[c]["median"]) for s in settings for c in s.conditions) - 1
    for k, (floor, owners) in enumerate(floors.items()):
        label = "oracle floor" if len(floors) == 1 else f"oracle floor ({as_text(owners[0].name)}…)"
        fig.add_trace(
            go.Scatter(
                x=[0, horizon],
                y=[floor, floor],
                mode="lines",
                line={"color": "black", "dash": "dot", "width": 1.5},
                name=label,
                hovertemplate=f"{label} %{{y:.4g}}<extra></extra>",
                meta={"kind": "floor", "settings": [s.name for s in owners], "index": k},
            )
        )
    fig.update_layout(
        template=TEMPLATE,
        height=460,
        margin={"l": 60, "r": 20, "t": 30, "b": 50},
        xaxis_title="step",
        yaxis={"title": "MSE of φ̂ (normalised units)", "type": "log"},
        legend={"orientation": "v"},
    )
    return fig


def coverage_figure(settings: list[Setting]):
    """The median over trials of the 95 % intervals' coverage at every step."""
    fig = go.Figure()
    many = len(settings) > 1
    horizon = 0
    for i, s in enumerate(settings):
        for j, cond in enumerate(s.conditions):
            if "coverage95_median" not in s.summary[cond]:
                continue  # a run from before calibration was scored
            cov = np.asarray(s.summary[cond]["coverage95_median"], dtype=np.float64)
            horizon = max(horizon, len(cov) - 1)
            label = _curve_label(s, cond, many)
            tint = PALETTE[(i if many else j) % len(PALETTE)]
            fig.add_trace(
                go.Scatter(
                    x=np.arange(len(cov)),
                    y=cov,
                    mode="lines",
                    line={"color": tint, "dash": DASHES[j % len(DASHES)] if many else "solid"},
                    name=label,
                    hovertemplate=f"{label}<br>step %{{x}}<br>95 % coverage "
                    "%{y:.3f}<extra></extra>",
                    meta={"kind": "coverage", "setting": s.name, "condition": cond},
                )
            )
    lowest = min(min(t.y) for t in fig.data) if fig.data else 0.95
    low = max(0.0, math.floor(min(lowest, 0.9) * 20) / 20 - 0.05)
    fig.add_trace(reference_line([0, horizon], [0.95, 0.95], "nominal 0.95", "nominal"))
    fig.update_layout(
        template=TEMPLATE,
        height=380,
        margin={"l": 60, "r": 20, "t": 30, "b": 50},
        xaxis_title="step",
        yaxis={"title": "share of cells inside φ̂'s 95 % interval", "range": [low, 1.01]},
    )
    return fig


def cells_figure(settings: list[Setting]):
    """Median distinct cells visited by the team, one bar trace per condition."""
    fig = go.Figure()
    conditions: list[str] = []
    for s in settings:
        conditions += [c for c in s.conditions if c not in conditions]
    for j, cond in enumerate(conditions):
        have = [
            s
            for s in settings
            if cond in s.conditions and "distinct_cells_median" in s.summary[cond]
        ]
        if not have:
            continue
        fig.add_trace(
            go.Bar(
                x=[as_text(s.name) for s in have],
                y=[float(s.summary[cond]["distinct_cells_median"]) for s in have],
                name=as_text(cond),
                marker_color=PALETTE[j % len(PALETTE)],
                hovertemplate=f"{as_text(cond)}<br>%{{x}}: %{{y:.0f}} cells<extra></extra>",
                meta={"kind": "cells", "condition": cond},
            )
        )
    fig.update_layout(
        template=TEMPLATE,
        height=320,
        barmode="group",
        margin={"l": 60, "r": 20, "t": 30, "b": 50},
        yaxis_title="distinct cells visited (median)",
    )
    return fig


def frame_indices(n_steps: int, most: int = MAX_FRAMES) -> np.ndarray:
    """Evenly spread positions of a step slider, the first and the last step included."""
    if n_steps <= most:
        return np.arange(n_steps)
    return np.unique(np.round(np.linspace(0, n_steps - 1, most)).astype(np.int64))


def f32(a: np.ndarray) -> np.ndarray:
    """Maps travel as float32 (half the bytes; far below what a colour scale shows)."""
    return np.asarray(a, dtype=np.float32)


def heatmap(x, y, z, axis: str, latent: str, what: str):
    """One panel of a map: values per cell (NaN off the water), hover in physical units."""
    return go.Heatmap(
        x=x,
        y=y,
        z=f32(z),
        coloraxis=axis,
        hovertemplate=f"x %{{x:.0f}} m<br>y %{{y:.0f}} m<br>{as_text(latent)} {what} "
        f"%{{z:.4g}} {as_text(units_of(latent))}<extra></extra>",
        meta={"kind": "map", "layer": what},
    )


def colour_axes(latent: str, bar_x: float, bar_len: float, **ranges) -> dict:
    """The value axis (viridis) and the sd axis (magma, from 0) of a map's panels;
    ``ranges``: ``cmin``, ``cmax`` of the first, ``sd_max`` of the second."""
    unit = as_text(units_of(latent))
    bar = {"len": bar_len, "thickness": 12}
    value = {
        "colorscale": "Viridis",
        "colorbar": {"title": {"text": f"{as_text(latent)} ({unit})"}, "x": bar_x, **bar},
    }
    value.update({k: ranges[k] for k in ("cmin", "cmax") if k in ranges})
    sd = {
        "colorscale": "Magma",
        "cmin": 0.0,
        "colorbar": {"title": {"text": f"sd ({unit})"}, "x": 1.0, **bar},
    }
    if "sd_max" in ranges:
        sd["cmax"] = ranges["sd_max"]
    return {"coloraxis": value, "coloraxis2": sd}


def metric_axes(fig, panels: int, y_labels_everywhere: bool) -> None:
    """Panels in metres, one metre as long across as up, plain numbers on the ticks."""
    for k in range(1, panels + 1):
        suffix = "" if k == 1 else str(k)
        fig.layout[f"yaxis{suffix}"].update(
            scaleanchor=f"x{suffix}",
            showticklabels=y_labels_everywhere or k == 1,
            tickformat=".0f",
        )
        fig.layout[f"xaxis{suffix}"].update(constrain="domain", tickformat=".0f", title="x (m)")
    fig.layout.yaxis.title = "y (m)"


def track_trace(r: int, label: str, x, y, panel: int, marker: dict, hover: str, **extra):
    """Robot r's track on one panel, in its colour; the legend shows it once (panel 1).
    ``label`` and ``hover`` are plotly text: names in them already :func:`as_text`."""
    colour = PALETTE[r % len(PALETTE)]
    return go.Scatter(
        x=x,
        y=y,
        mode="lines+markers",
        line={"color": colour, "width": 2},
        marker={**marker, "color": colour},
        name=label,
        legendgroup=f"robot-{r}",
        showlegend=panel == 1,
        hovertemplate=hover,
        meta={"kind": "track", "robot": r, "panel": panel},
        **extra,
    )


def _track_path(m: MapData, r: int, t: int) -> dict:
    """Robot r's track up to step t: positions (float32, as the maps) and a marker only at
    the robot's current position (sizes as bytes)."""
    xy = m.robot_xy[: t + 1, r]
    size = np.zeros(len(xy), dtype=np.uint8)
    size[-1] = 10
    return {"x": f32(xy[:, 0]), "y": f32(xy[:, 1]), "marker": {"size": size}}


def _map_track(m: MapData, r: int, t: int, panel: int):
    """Robot r's track up to step t on one panel of a map, labelled with its sensor."""
    pts = _track_path(m, r, t)
    label = f"robot {r} ({as_text(m.sensors[r])})"
    hover = f"{label}<br>x %{{x:.0f}} m<br>y %{{y:.0f}} m<extra></extra>"
    marker = {**pts["marker"], "line": {"width": 0}}
    return track_trace(r, label, pts["x"], pts["y"], panel, marker, hover)


def _map_frames(m: MapData, frames_at: np.ndarray) -> list:
    """The slider's frames of a map: the belief's two maps and the tracks at each step."""
    N = m.robot_xy.shape[1]
    moving = [1, 2] + list(range(3, 3 + 3 * N))
    frames = []
    # A frame carries only what changes (the two maps' values, the tracks' points); the
    # rest of each trace (axes, colours, hover text) stays as first drawn.
    for t in frames_at:
        data = [go.Heatmap(z=f32(m.mean[t])), go.Heatmap(z=f32(m.sd[t]))]
        data += [go.Scatter(**_track_path(m, r, int(t))) for _ in (1, 2, 3) for r in range(N)]
        frames.append(go.Frame(name=str(int(m.steps[t])), data=data, traces=moving))
    return frames


def _step_controls(frames: list) -> dict:
    """A map's step slider (at the last frame) and its play / pause buttons, as layout."""
    anim = {
        "mode": "immediate",
        "frame": {"duration": 0, "redraw": True},
        "transition": {"duration": 0},
    }
    play = {"frame": {"duration": 120, "redraw": True}, "transition": {"duration": 0}}
    return {
        "sliders": [
            {
                "active": len(frames) - 1,
                "currentvalue": {"prefix": "step "},
                "pad": {"t": 50},
                "x": 0.12,
                "len": 0.88,
                "font": {"size": 9},
                "steps": [
                    {"label": f.name, "method": "animate", "args": [[f.name], anim]} for f in frames
                ],
            }
        ],
        "updatemenus": [
            {
                "type": "buttons",
                "showactive": False,
                "direction": "left",
                "x": 0.0,
                "y": -0.2,
                "xanchor": "left",
                "yanchor": "top",
                "buttons": [
                    {
                        "label": "play",
                        "method": "animate",
                        "args": [None, {**play, "fromcurrent": True}],
                    },
                    {"label": "pause", "method": "animate", "args": [[None], anim]},
                ],
            }
        ],
    }


def map_figure(m: MapData, latent: str, title: str):
    """Truth, belief mean and belief sd side by side, the robots' tracks over each, and
    a step slider (with play) that moves the belief and the tracks through the mission."""
    frames_at = frame_indices(len(m.steps))
    last = int(frames_at[-1])
    fig = make_subplots(
        rows=1,
        cols=3,
        subplot_titles=("truth", "belief mean", "belief sd"),
        horizontal_spacing=0.04,
    )
    lo = float(np.nanmin([np.nanmin(m.truth), np.nanmin(m.mean[frames_at])]))
    hi = float(np.nanmax([np.nanmax(m.truth), np.nanmax(m.mean[frames_at])]))
    sd_hi = float(np.nanmax(m.sd[frames_at]))

    fig.add_trace(heatmap(m.x, m.y, m.truth, "coloraxis", latent, "truth"), 1, 1)
    fig.add_trace(heatmap(m.x, m.y, m.mean[last], "coloraxis", latent, "mean"), 1, 2)
    fig.add_trace(heatmap(m.x, m.y, m.sd[last], "coloraxis2", latent, "sd"), 1, 3)
    for panel in (1, 2, 3):
        for r in range(m.robot_xy.shape[1]):
            fig.add_trace(_map_track(m, r, last, panel), 1, panel)
    frames = _map_frames(m, frames_at)
    fig.frames = frames
    fig.update_layout(
        template=TEMPLATE,
        title={"text": as_text(title), "x": 0.01, "y": 0.98, "font": {"size": 14}},
        height=520,
        margin={"l": 50, "r": 20, "t": 90, "b": 40},
        **colour_axes(latent, 0.64, 0.6, cmin=lo, cmax=hi, sd_max=sd_hi),
        legend={"orientation": "h", "x": 0.3, "y": 1.17, "yanchor": "bottom"},
        **_step_controls(frames),
    )
    metric_axes(fig, 3, y_labels_everywhere=False)
    return fig

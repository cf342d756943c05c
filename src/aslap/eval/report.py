"""``aslap report``: one self-contained HTML file a person opens, offline.

Field laptops and CI have no internet, so nothing may leave the file: plotly.js and the
styles are inlined, and every figure's data travels as plotly's base64 typed arrays.
plotly is the library because its figures zoom, hover and animate (the maps' step
slider) without a server, and a figure is plain JSON that a browser test can read back.

Two kinds of folder make a report:

- an experiment or sweep (``summary.json``): the MSE median and its 25–75 % band per
  setting and condition with the oracle floor, 95 % coverage over steps, distinct cells
  visited, each setting's map of its representative trial (truth, belief mean and sd,
  the robots' tracks, a step slider), the resolved configuration and the world;
- a field session (``session.json``): the live belief with each robot's track, its
  readings and its next waypoint.

Every figure's traces carry ``meta`` (what the trace is: ``median``, ``band``, ``track``,
``waypoint``…, and its setting, condition or robot), so tests and scripts can find them.
"""

from __future__ import annotations

import base64
import gzip
import html
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aslap import __version__
from aslap.errors import InputError
from aslap.gis import units_of
from aslap.io import atomic_write

MAPS = ("auto", "require", "none")
MAX_FRAMES = 51  # slider positions of a map: enough to follow a mission, small to mail
PLOT_CONFIG = {"displaylogo": False, "responsive": True}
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


@dataclass
class Section:
    title: str
    anchor: str
    parts: list[str] = field(default_factory=list)


@dataclass
class Setting:
    """One setting of an experiment as its summary.json tells it."""

    name: str
    params: dict[str, Any]
    summary: dict[str, Any]

    @property
    def conditions(self) -> list[str]:
        return [c for c in self.summary["config"]["conditions"] if c in self.summary]


# ---------------------------------------------------------------------------- reading


def _damaged(path: Path, why: str) -> InputError:
    return InputError(f"{path}: damaged summary.json ({why})")


def read_settings(folder: Path) -> tuple[list[Setting], dict[str, Any]]:
    """The settings of the experiment in ``folder`` and its top-level summary, checked
    enough that the report can be built from them."""
    path = folder / "summary.json"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _damaged(path, f"not JSON: {exc}") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror})") from None
    if not isinstance(doc, dict):
        raise _damaged(path, "not a JSON object")
    if "settings" in doc:
        entries = doc["settings"]
        if not isinstance(entries, list) or not entries:
            raise _damaged(path, "'settings' is not a non-empty list")
        try:
            settings = [Setting(str(e["name"]), dict(e["params"]), e["summary"]) for e in entries]
        except (KeyError, TypeError, ValueError) as exc:
            raise _damaged(path, f"a setting lacks {exc}") from None
    else:
        settings = [Setting(str(doc.get("setting", "base")), {}, doc)]
    for s in settings:
        _check_summary(path, s)
    if not any(s.summary.get("trials_done") for s in settings):
        raise InputError(f"{folder}: the experiment has no finished trial to report")
    return settings, doc


def _check_summary(path: Path, s: Setting) -> None:
    sm = s.summary
    if not isinstance(sm, dict):
        raise _damaged(path, f"setting {s.name!r} is not a JSON object")
    for key in ("config", "world", "oracle_floor", "trials_done"):
        if key not in sm:
            raise _damaged(path, f"setting {s.name!r} lacks {key!r}")
    try:
        conditions = list(sm["config"]["conditions"])
        float(sm["oracle_floor"])
        int(sm["trials_done"])
        str(sm["world"]["latent"])
    except (KeyError, TypeError, ValueError) as exc:
        raise _damaged(path, f"setting {s.name!r}: {type(exc).__name__} {exc}") from None
    lengths = set()
    for cond in conditions:
        if cond not in sm:
            continue
        for key in ("median", "q25", "q75", "coverage95_median"):
            values = sm[cond].get(key) if isinstance(sm[cond], dict) else None
            if not isinstance(values, list) or not values:
                raise _damaged(path, f"setting {s.name!r}, {cond}: no {key!r} curve")
            try:
                [float(v) for v in values]
            except (TypeError, ValueError):
                raise _damaged(
                    path, f"setting {s.name!r}, {cond}: {key!r} holds a non-number"
                ) from None
            lengths.add(len(values))
    if len(lengths) > 1:
        raise _damaged(path, f"setting {s.name!r}: its curves differ in length")


@dataclass
class MapData:
    """One condition's representative trial, from its belief.nc (physical units)."""

    condition: str
    steps: np.ndarray  # (T,)
    x: np.ndarray  # (cols,) cell centres, metres, ascending
    y: np.ndarray  # (rows,) ascending
    truth: np.ndarray  # (rows, cols), NaN off the water
    mean: np.ndarray  # (T, rows, cols)
    sd: np.ndarray  # (T, rows, cols)
    robot_xy: np.ndarray  # (T, N, 2)
    sensors: list[str]


def read_map(path: Path, latent: str, condition: str) -> MapData:
    """The latent's truth, mean and sd per step and the robots' positions."""
    import xarray as xr

    try:
        with xr.open_dataset(path, engine="scipy") as ds:
            ds.load()
    except FileNotFoundError:
        raise InputError(f"{path}: missing (summary.json records a map here)") from None
    except Exception as exc:  # netCDF readers raise many kinds; all mean the same here
        raise InputError(f"{path}: damaged belief.nc ({type(exc).__name__}: {exc})") from None
    need = [f"{latent}_mean", f"{latent}_var", f"{latent}_truth", "robot_x", "robot_y"]
    missing = [v for v in need if v not in ds]
    if missing:
        raise InputError(
            f"{path}: lacks {', '.join(missing)} (written by an older aslap; run the "
            "experiment again into a new folder for its maps)"
        )
    # belief.nc stores rows north first; plotly's heatmaps want ascending y.
    flip = slice(None, None, -1)
    sensors = ds["robot_sensor"].values
    return MapData(
        condition=condition,
        steps=ds["step"].values.astype(np.int64),
        x=ds["x"].values.astype(np.float64),
        y=ds["y"].values[flip].astype(np.float64),
        truth=ds[f"{latent}_truth"].values[flip],
        mean=ds[f"{latent}_mean"].values[:, flip],
        sd=np.sqrt(np.maximum(ds[f"{latent}_var"].values[:, flip], 0.0)),
        robot_xy=np.stack([ds["robot_x"].values, ds["robot_y"].values], axis=-1),
        sensors=[v.decode() if isinstance(v, bytes) else str(v) for v in sensors],
    )


# ---------------------------------------------------------------------------- figures


def _go():
    import plotly.graph_objects as go

    return go


def _rgba(hex_colour: str, alpha: float) -> str:
    r, g, b = (int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r},{g},{b},{alpha})"


def _curve_label(s: Setting, cond: str, many: bool) -> str:
    return f"{s.name} · {cond}" if many else cond


def mse_figure(settings: list[Setting]):
    """MSE median per setting and condition, its 25–75 % band, the oracle floor."""
    go = _go()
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
                go.Scatter(
                    x=np.r_[steps, steps[::-1]],
                    y=np.r_[c["q75"], c["q25"][::-1]],
                    fill="toself",
                    fillcolor=_rgba(tint, 0.15),
                    line={"width": 0},
                    hoverinfo="skip",
                    showlegend=False,
                    legendgroup=group,
                    name=f"{label} 25–75 %",
                    meta={"kind": "band", "setting": s.name, "condition": cond},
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
                    hovertemplate=f"{html.escape(label)}<br>step %{{x}}<br>median MSE "
                    "%{y:.4g}<extra></extra>",
                    meta={"kind": "median", "setting": s.name, "condition": cond},
                )
            )
    floors: dict[float, list[Setting]] = {}  # settings on one world share one floor
    for s in settings:
        floors.setdefault(float(s.summary["oracle_floor"]), []).append(s)
    horizon = max(len(s.summary[c]["median"]) for s in settings for c in s.conditions) - 1
    for k, (floor, owners) in enumerate(floors.items()):
        label = "oracle floor" if len(floors) == 1 else f"oracle floor ({owners[0].name}…)"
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
    go = _go()
    fig = go.Figure()
    many = len(settings) > 1
    horizon = 0
    for i, s in enumerate(settings):
        for j, cond in enumerate(s.conditions):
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
                    hovertemplate=f"{html.escape(label)}<br>step %{{x}}<br>95 % coverage "
                    "%{y:.3f}<extra></extra>",
                    meta={"kind": "coverage", "setting": s.name, "condition": cond},
                )
            )
    lowest = min(min(t.y) for t in fig.data) if fig.data else 0.95
    low = max(0.0, math.floor(min(lowest, 0.9) * 20) / 20 - 0.05)
    fig.add_trace(
        go.Scatter(
            x=[0, horizon],
            y=[0.95, 0.95],
            mode="lines",
            line={"color": "black", "dash": "dot", "width": 1.5},
            name="nominal 0.95",
            hoverinfo="skip",
            meta={"kind": "nominal"},
        )
    )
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
    go = _go()
    fig = go.Figure()
    conditions: list[str] = []
    for s in settings:
        conditions += [c for c in s.conditions if c not in conditions]
    for j, cond in enumerate(conditions):
        have = [s for s in settings if cond in s.conditions]
        fig.add_trace(
            go.Bar(
                x=[s.name for s in have],
                y=[float(s.summary[cond]["distinct_cells_median"]) for s in have],
                name=cond,
                marker_color=PALETTE[j % len(PALETTE)],
                hovertemplate=f"{cond}<br>%{{x}}: %{{y:.0f}} cells<extra></extra>",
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


def _f32(a: np.ndarray) -> np.ndarray:
    """Maps travel as float32 (half the bytes; far below what a colour scale shows)."""
    return np.asarray(a, dtype=np.float32)


def map_figure(m: MapData, latent: str, title: str):
    """Truth, belief mean and belief sd side by side, the robots' tracks over each, and
    a step slider (with play) that moves the belief and the tracks through the mission."""
    from plotly.subplots import make_subplots

    go = _go()
    unit = units_of(latent)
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

    def heat(z, axis, what):
        return go.Heatmap(
            x=m.x,
            y=m.y,
            z=_f32(z),
            coloraxis=axis,
            hovertemplate=f"x %{{x:.0f}} m<br>y %{{y:.0f}} m<br>{latent} {what} "
            f"%{{z:.4g}} {unit}<extra></extra>",
            meta={"kind": "map", "layer": what},
        )

    fig.add_trace(heat(m.truth, "coloraxis", "truth"), 1, 1)
    fig.add_trace(heat(m.mean[last], "coloraxis", "mean"), 1, 2)
    fig.add_trace(heat(m.sd[last], "coloraxis2", "sd"), 1, 3)
    N = m.robot_xy.shape[1]

    def path(r, t):
        """A track up to step t: positions (float32, as the maps) and a marker only at
        the robot's current position (sizes as bytes)."""
        xy = m.robot_xy[: t + 1, r]
        size = np.zeros(len(xy), dtype=np.uint8)
        size[-1] = 10
        return {"x": _f32(xy[:, 0]), "y": _f32(xy[:, 1]), "marker": {"size": size}}

    def track(r, t, panel):
        pts = path(r, t)
        return go.Scatter(
            x=pts["x"],
            y=pts["y"],
            mode="lines+markers",
            line={"color": PALETTE[r % len(PALETTE)], "width": 2},
            marker={**pts["marker"], "color": PALETTE[r % len(PALETTE)], "line": {"width": 0}},
            name=f"robot {r} ({m.sensors[r]})",
            legendgroup=f"robot-{r}",
            showlegend=panel == 1,
            hovertemplate=f"robot {r} ({m.sensors[r]})<br>x %{{x:.0f}} m<br>y %{{y:.0f}} m"
            "<extra></extra>",
            meta={"kind": "track", "robot": r, "panel": panel},
        )

    for panel in (1, 2, 3):
        for r in range(N):
            fig.add_trace(track(r, last, panel), 1, panel)
    moving = [1, 2] + list(range(3, 3 + 3 * N))
    frames = []
    # A frame carries only what changes (the two maps' values, the tracks' points); the
    # rest of each trace (axes, colours, hover text) stays as first drawn.
    for t in frames_at:
        data = [go.Heatmap(z=_f32(m.mean[t])), go.Heatmap(z=_f32(m.sd[t]))]
        data += [go.Scatter(**path(r, int(t))) for _ in (1, 2, 3) for r in range(N)]
        frames.append(go.Frame(name=str(int(m.steps[t])), data=data, traces=moving))
    fig.frames = frames
    anim = {
        "mode": "immediate",
        "frame": {"duration": 0, "redraw": True},
        "transition": {"duration": 0},
    }
    play = {"frame": {"duration": 120, "redraw": True}, "transition": {"duration": 0}}
    fig.update_layout(
        template=TEMPLATE,
        title={"text": html.escape(title), "x": 0.01, "y": 0.98, "font": {"size": 14}},
        height=520,
        margin={"l": 50, "r": 20, "t": 90, "b": 40},
        coloraxis={
            "colorscale": "Viridis",
            "cmin": lo,
            "cmax": hi,
            "colorbar": {
                "title": {"text": f"{latent} ({unit})"},
                "x": 0.64,
                "len": 0.6,
                "thickness": 12,
            },
        },
        coloraxis2={
            "colorscale": "Magma",
            "cmin": 0.0,
            "cmax": sd_hi,
            "colorbar": {"title": {"text": f"sd ({unit})"}, "x": 1.0, "len": 0.6, "thickness": 12},
        },
        legend={"orientation": "h", "x": 0.3, "y": 1.17, "yanchor": "bottom"},
        sliders=[
            {
                "active": len(frames_at) - 1,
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
        updatemenus=[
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
    )
    for k in (1, 2, 3):
        suffix = "" if k == 1 else str(k)
        fig.layout[f"yaxis{suffix}"].update(
            scaleanchor=f"x{suffix}", showticklabels=k == 1, tickformat=".0f"
        )
        fig.layout[f"xaxis{suffix}"].update(constrain="domain", tickformat=".0f")
    fig.layout.yaxis.title = "y (m)"
    fig.layout.xaxis.title = "x (m)"
    return fig


# ---------------------------------------------------------------------------- HTML


FIGURE_TYPE = "application/x-aslap-figure"  # a packed figure's <script> type


def pack(text: str) -> str:
    """gzip (no timestamp: the same run gives the same file) then base64."""
    return base64.b64encode(gzip.compress(text.encode("utf-8"), 9, mtime=0)).decode("ascii")


def unpack(blob: str) -> str:
    return gzip.decompress(base64.b64decode(blob)).decode("utf-8")


def _figure_html(fig, div_id: str) -> str:
    """A figure's place and its packed JSON (data, layout, frames; numpy arrays as
    plotly's base64 typed arrays), drawn by the page's loader."""
    fig.to_dict()  # validates
    return (
        f"<div id='{div_id}' class='figure'></div>"
        f"<script type='{FIGURE_TYPE}' data-target='{div_id}'>{pack(fig.to_json())}</script>"
    )


def packed_figures(page: str) -> dict[str, dict]:
    """The figures of a report, by div id, as plotly JSON (for tests and scripts)."""
    found = re.findall(
        rf"<script type='{FIGURE_TYPE}' data-target='([^']+)'>([A-Za-z0-9+/=]+)</script>", page
    )
    return {target: json.loads(unpack(blob)) for target, blob in found}


# The page's loader. Packed, plotly.js and the figures' data take a third of the bytes
# (the report is mailed); browsers unpack gzip natively (DecompressionStream: Chrome 80,
# Firefox 113, Safari 16.4), so the loader is a few lines and makes no request.
LOADER = """
(async () => {
  const unpack = async (b64) => {
    const bin = atob(b64.trim());
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
    return await new Response(stream).text();
  };
  const status = document.getElementById("aslap-status");
  try {
    if (typeof DecompressionStream === "undefined") {
      throw new Error("this browser cannot unpack the report (it needs Chrome 80, " +
                      "Firefox 113, Safari 16.4 or later)");
    }
    const lib = document.createElement("script");
    lib.textContent = await unpack(document.getElementById("plotly-js").textContent);
    document.head.appendChild(lib);
    const config = CONFIG;
    for (const el of document.querySelectorAll("script[type='FIGURE_TYPE']")) {
      const fig = JSON.parse(await unpack(el.textContent));
      const div = document.getElementById(el.dataset.target);
      await Plotly.newPlot(div, fig.data, fig.layout, config);
      if (fig.frames) await Plotly.addFrames(div, fig.frames);
    }
    status.remove();
    document.body.dataset.ready = "yes";
  } catch (err) {
    status.textContent = "The figures could not be drawn: " + err.message;
    document.body.dataset.ready = "failed";
    console.error("aslap report: " + err.message);
  }
})();
"""


def _table(rows: list[tuple[str, Any]]) -> str:
    body = "".join(
        f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>" for k, v in rows
    )
    return f"<table class='kv'>{body}</table>"


def _grid_table(head: list[str], rows: list[list[Any]]) -> str:
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in head)
    b = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows
    )
    return f"<table class='grid'><thead><tr>{h}</tr></thead><tbody>{b}</tbody></table>"


def _pre_json(doc: Any) -> str:
    return f"<pre>{html.escape(json.dumps(doc, indent=2, sort_keys=True))}</pre>"


CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#222}
header{background:#123a5a;color:#fff;padding:14px 24px}
header h1{margin:0;font-size:20px} header p{margin:4px 0 0;font-size:13px;opacity:.85}
nav{padding:8px 24px;border-bottom:1px solid #ddd;font-size:14px}
nav a{margin-right:16px;color:#123a5a}
main{padding:0 24px 40px;max-width:1400px}
h2{border-bottom:1px solid #ccc;padding-bottom:4px;margin-top:32px}
h3{margin-bottom:4px}
table{border-collapse:collapse;font-size:13px;margin:8px 0}
td,th{border:1px solid #ddd;padding:3px 8px;text-align:left}
table.grid td{text-align:right} table.grid td:first-child{text-align:left}
pre{background:#f6f8fa;padding:8px;font-size:12px;overflow:auto;max-height:420px}
.note{color:#555;font-size:13px}
"""


def render(title: str, subtitle: str, sections: list[Section]) -> str:
    """The page: plotly.js packed once, each section, and the loader that draws."""
    from plotly.offline import get_plotlyjs

    nav = "".join(f"<a href='#{s.anchor}'>{html.escape(s.title)}</a>" for s in sections)
    body = "".join(
        f"<section id='{s.anchor}'><h2>{html.escape(s.title)}</h2>{''.join(s.parts)}</section>"
        for s in sections
    )
    loader = LOADER.replace("CONFIG", json.dumps(PLOT_CONFIG)).replace("FIGURE_TYPE", FIGURE_TYPE)
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>"
        f"<header><h1>{html.escape(title)}</h1><p>{html.escape(subtitle)}</p></header>"
        f"<nav>{nav}</nav><p id='aslap-status' class='note'>Drawing the figures…</p>"
        "<noscript><p class='note'>The figures need JavaScript; the tables below do "
        "not.</p></noscript>"
        f"<main>{body}</main>"
        f"<script type='application/x-gzip-base64' id='plotly-js'>{pack(get_plotlyjs())}</script>"
        f"<script>{loader}</script></body></html>\n"
    )


# ---------------------------------------------------------------------------- reports


def _steps_table(settings: list[Setting]) -> str:
    T = max(len(s.summary[c]["median"]) for s in settings for c in s.conditions) - 1
    steps = [t for t in (0, 10, 25, 50, 75, 100, 150) if t <= T]
    if T not in steps:
        steps.append(T)
    rows = []
    for s in settings:
        floor = float(s.summary["oracle_floor"])
        for cond in s.conditions:
            med = s.summary[cond]["median"]
            cov = s.summary[cond]["coverage95_median"]
            cells = [f"{med[t]:.5f}" if t < len(med) else "" for t in steps]
            rows.append(
                [
                    s.name,
                    cond,
                    *cells,
                    f"{med[-1] / floor:.2f}×",
                    f"{cov[-1]:.2f}",
                    f"{s.summary[cond].get('distinct_cells_median', float('nan')):.0f}",
                ]
            )
    head = [
        "setting",
        "condition",
        *[f"step {t}" for t in steps],
        "final / floor",
        "coverage (final)",
        "distinct cells",
    ]
    return _grid_table(head, rows)


def _world_rows(world: dict[str, Any]) -> list[tuple[str, Any]]:
    g = world.get("grid", {})
    cell = g.get("cell_m", [math.nan, math.nan])
    return [
        ("data source", world.get("source", "?")),
        ("source SHA-256", world.get("source_sha256", "not recorded (older aslap)")),
        ("CRS", world.get("crs", "?")),
        ("grid (rows × cols)", " × ".join(str(v) for v in g.get("shape", []))),
        ("cell size (m)", " × ".join(f"{v:.2f}" for v in cell)),
        ("grid origin (m)", ", ".join(f"{v:.2f}" for v in g.get("origin_m", []))),
        ("water cells", g.get("water_cells", "?")),
        ("samples", world.get("samples", "?")),
        (
            "observables → latent",
            f"{', '.join(world.get('observables', []))} → {world.get('latent', '?')}",
        ),
    ]


def experiment_report(folder: Path, maps: str = "auto") -> str:
    """The HTML report of the experiment or sweep whose results are in ``folder``."""
    settings, top = read_settings(folder)
    settings = [s for s in settings if s.conditions]
    latent = settings[0].summary["world"]["latent"]
    kind = "sweep" if "settings" in top else "experiment"
    trials = ", ".join(f"{s.name}: {s.summary['trials_done']}" for s in settings)
    sections = [
        Section(
            "Error",
            "error",
            [
                "<p class='note'>Median MSE of φ̂'s mean against the truth over all water "
                "cells, with the 25–75 % band over trials; the oracle floor is g applied to "
                "the true observables, the error no sampling removes. Trials done: "
                f"{html.escape(trials)}.</p>",
                _figure_html(mse_figure(settings), "fig-mse"),
                _steps_table(settings),
            ],
        ),
        Section(
            "Calibration and coverage",
            "calibration",
            [
                "<p class='note'>Median over trials of the share of water cells whose truth "
                "lies inside φ̂'s 95 % interval (calibrated: near 0.95), and the median "
                "number of distinct cells the team visited.</p>",
                _figure_html(coverage_figure(settings), "fig-coverage"),
                _figure_html(cells_figure(settings), "fig-cells"),
            ],
        ),
    ]
    if maps != "none":
        sections.append(_maps_section(folder, settings, latent, maps))
    config = Section("Configuration and world", "config")
    for s in settings:
        sm = s.summary
        config.parts += [
            f"<h3>{html.escape(s.name)}</h3>",
            _table(
                [
                    ("swept parameters", json.dumps(s.params) if s.params else "none"),
                    ("trials done", sm["trials_done"]),
                    ("oracle floor (normalised MSE)", f"{float(sm['oracle_floor']):.6f}"),
                    ("results written by aslap", sm.get("aslap_version", "?")),
                ]
                + _world_rows(sm["world"])
            ),
            "<details><summary>resolved configuration</summary>",
            _pre_json(sm["config"]),
            "</details>",
        ]
    sections.append(config)
    manifest = folder / "manifest.json"
    revision = ""
    if manifest.is_file():
        try:
            revision = json.loads(manifest.read_text(encoding="utf-8")).get("source_revision", "")
        except (ValueError, OSError, AttributeError):
            revision = ""
    subtitle = (
        f"{kind} in {folder.resolve().name}: {len(settings)} setting(s), "
        f"{' / '.join(settings[0].conditions)}; results by aslap "
        f"{top.get('aslap_version', '?')}{f' ({revision[:12]})' if revision else ''}; "
        f"report by aslap {__version__}"
    )
    return render(f"aslap {kind}: {folder.resolve().name}", subtitle, sections)


def _maps_section(folder: Path, settings: list[Setting], latent: str, maps: str) -> Section:
    sec = Section("Maps", "maps")
    sec.parts.append(
        "<p class='note'>One representative trial per setting (drawn from its seed), "
        "each condition on the same starts. Drag the slider or press play to follow the "
        f"mission; hover for values in {html.escape(units_of(latent))}.</p>"
    )
    missing = [s.name for s in settings if not isinstance(s.summary.get("maps"), dict)]
    if missing and maps == "require":
        raise InputError(
            f"{folder}: no maps for setting(s) {', '.join(missing)} (the run predates aslap's "
            "maps); run the experiment again into a new folder, or use --maps auto"
        )
    k = 0
    for s in settings:
        info = s.summary.get("maps")
        if not isinstance(info, dict):
            sec.parts.append(
                f"<h3>{html.escape(s.name)}</h3><p class='note'>This run has no map for this "
                "setting (it predates aslap's maps).</p>"
            )
            continue
        try:
            base = folder / str(info["folder"])
            trial = int(info["trial"])
            conds = [str(c) for c in info["conditions"]]
        except (KeyError, TypeError, ValueError):
            raise _damaged(
                folder / "summary.json", f"setting {s.name!r}: its 'maps' entry"
            ) from None
        for cond in conds:
            m = read_map(base / cond / "belief.nc", latent, cond)
            title = f"{s.name} · {cond} · trial {trial}"
            sec.parts.append(_figure_html(map_figure(m, latent, title), f"fig-map-{k}"))
            k += 1
    return sec


def session_report(folder: Path) -> str:
    """The HTML report of the field session in ``folder``: its live map."""
    from aslap.field.store import open_session

    session, state = open_session(folder)
    model, world = session.model, session.model.world
    latent = world.latent
    unit = units_of(latent)
    g = world.grid
    mean, sd = session.latent()
    rows, cols = g.shape
    x = g.origin[0] + (np.arange(cols) + 0.5) * g.cell[0]
    y = g.origin[1] + (np.arange(rows) + 0.5) * g.cell[1]
    fig = session_figure(session, x, y, g.to_image(mean), g.to_image(sd), latent, unit)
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
                _figure_html(fig, "fig-session"),
            ],
        ),
        Section(
            "Robots and next waypoints",
            "robots",
            [
                _grid_table(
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
                _grid_table(
                    ["robot", "sensor", "step", "time (s)", "lat", "lon", "value"], readings
                )
                if readings
                else "<p class='note'>No readings yet.</p>"
            ],
        ),
        Section(
            "Session",
            "session",
            [
                _table(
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
    del state, model
    title = f"aslap session: {folder.resolve().name}"
    return render(
        title,
        f"step {status['step']}, {len(robots)} robots, report by aslap {__version__}",
        sections,
    )


def session_figure(session, x, y, mean_img, sd_img, latent: str, unit: str):
    """The session's φ̂ mean and sd with tracks, readings and next waypoints."""
    from plotly.subplots import make_subplots

    go = _go()
    model = session.model
    fig = make_subplots(
        rows=1, cols=2, subplot_titles=("belief mean", "belief sd"), horizontal_spacing=0.06
    )
    for panel, (img, what, axis) in enumerate(
        ((mean_img, "mean", "coloraxis"), (sd_img, "sd", "coloraxis2")), start=1
    ):
        fig.add_trace(
            go.Heatmap(
                x=x,
                y=y,
                z=_f32(img),
                coloraxis=axis,
                hovertemplate=f"x %{{x:.0f}} m<br>y %{{y:.0f}} m<br>{latent} {what} "
                f"%{{z:.4g}} {unit}<extra></extra>",
                meta={"kind": "map", "layer": what},
            ),
            1,
            panel,
        )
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
            fig.add_trace(
                go.Scatter(
                    x=tx,
                    y=ty,
                    mode="lines+markers",
                    line={"color": colour, "width": 2},
                    marker={"size": 6, "color": colour},
                    customdata=np.c_[values, times],
                    name=f"robot {r} ({name})",
                    legendgroup=f"robot-{r}",
                    showlegend=panel == 1,
                    hovertemplate=f"robot {r}: {name} %{{customdata[0]:.4g}} "
                    f"{units_of(name)}<br>time %{{customdata[1]:.0f}} s<extra></extra>",
                    meta={"kind": "track", "robot": r, "panel": panel},
                ),
                1,
                panel,
            )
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
        coloraxis={
            "colorscale": "Viridis",
            "colorbar": {
                "title": {"text": f"{latent} ({unit})"},
                "x": 0.46,
                "len": 0.7,
                "thickness": 12,
            },
        },
        coloraxis2={
            "colorscale": "Magma",
            "cmin": 0.0,
            "colorbar": {"title": {"text": f"sd ({unit})"}, "x": 1.0, "len": 0.7, "thickness": 12},
        },
        legend={"orientation": "h", "y": -0.12},
    )
    for k in (1, 2):
        suffix = "" if k == 1 else str(k)
        fig.layout[f"yaxis{suffix}"].update(scaleanchor=f"x{suffix}", tickformat=".0f")
        fig.layout[f"xaxis{suffix}"].update(constrain="domain", title="x (m)", tickformat=".0f")
    fig.layout.yaxis.title = "y (m)"
    return fig


def build_report(folder: str | Path, maps: str = "auto") -> str:
    """The report of whatever aslap results ``folder`` holds."""
    folder = Path(folder)
    if maps not in MAPS:
        raise InputError(f"--maps {maps!r}: use one of {', '.join(MAPS)}")
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder")
    if (folder / "session.json").is_file():
        if maps == "require" and not (folder / "maps").is_dir():
            raise InputError(f"{folder}: the session has no maps yet (run `aslap session step`)")
        return session_report(folder)
    if (folder / "summary.json").is_file():
        return experiment_report(folder, maps)
    if (folder / "mission.json").is_file():
        raise InputError(
            f"{folder}: a single simulated mission; its figures are mission.png and maps/ "
            "(aslap report takes an experiment, a sweep or a session folder)"
        )
    raise InputError(
        f"{folder}: no aslap results here (no summary.json of an experiment or sweep, no "
        "session.json of a session)"
    )


def write_report(folder: str | Path, out: str | Path | None = None, maps: str = "auto") -> Path:
    """Build the report and write it (``folder/report.html`` by default) atomically:
    on any error nothing is written."""
    folder = Path(folder)
    text = build_report(folder, maps)
    path = Path(out) if out is not None else folder / "report.html"
    if path.is_dir():
        raise InputError(f"--out {path}: is a folder")
    if not path.parent.is_dir():
        raise InputError(f"--out {path}: no folder {path.parent}")
    atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))
    return path

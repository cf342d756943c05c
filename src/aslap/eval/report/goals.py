"""The experiment report's goal section (``--goal``): each goal metric's median over
trials with its 25–75 % band at every step, per setting and condition (like the MSE
figure); a level set's reliability (how often the event held among cells given p in
each tenth of [0, 1]) as a figure and a table; and what the representative trial's
maps say at the end (the regions' areas, or where the extreme is).

All of it is read from summary.json (``summary[condition]["goal"]``, written by
:func:`aslap.sweep.assembly.goal_summary`, and ``summary["maps"]["goal"]``, by
:func:`aslap.gis.write_experiment_maps`); a run without a goal has no section."""

from __future__ import annotations

import html
import math
from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from aslap.eval.report.figures import (
    DASHES,
    PALETTE,
    TEMPLATE,
    as_text,
    band,
    reference_line,
)
from aslap.eval.report.page import Section, figure_html, grid_table
from aslap.eval.report.runs import Setting
from aslap.gis import describe_estimate, units_of
from aslap.world.metrics import EXTREME_METRICS, LEVEL_METRICS

#: What each metric is called on its axis; ``{units}``: the latent's.
METRIC_TITLES = {
    "misclassified_share": "share of cells misclassified",
    "uncertain_share": "share of cells uncertain",
    "brier": "Brier score of p",
    "location_error_m": "distance to the true extreme (m)",
    "regret": "regret ({units})",
}


def _goal(s: Setting, cond: str) -> dict[str, Any]:
    g = s.summary[cond].get("goal") if isinstance(s.summary[cond], dict) else None
    return g if isinstance(g, dict) else {}


def goal_metrics(settings: list[Setting]) -> list[str]:
    """The goal metrics any setting's conditions have, in goal.csv's order."""
    have = {k for s in settings for c in s.conditions for k in _goal(s, c)}
    return [k for k in (*LEVEL_METRICS, *EXTREME_METRICS) if k in have]


def goal_figure(settings: list[Setting]):
    """One panel per goal metric: its median over trials per setting and condition and
    the 25–75 % band, over steps. Traces' ``meta``: ``kind`` (``goal-median`` or
    ``goal-band``), ``metric``, ``setting``, ``condition``."""
    metrics = goal_metrics(settings)
    latent = settings[0].summary["world"]["latent"]
    titles = [METRIC_TITLES[k].format(units=units_of(latent)) for k in metrics]
    fig = make_subplots(rows=1, cols=len(metrics), subplot_titles=[as_text(t) for t in titles])
    many = len(settings) > 1
    for col, metric in enumerate(metrics, start=1):
        for i, s in enumerate(settings):
            for j, cond in enumerate(s.conditions):
                curve = _goal(s, cond).get(metric)
                if not isinstance(curve, dict):
                    continue
                med = np.asarray(curve["median"], dtype=np.float64)
                q25 = np.asarray(curve["q25"], dtype=np.float64)
                q75 = np.asarray(curve["q75"], dtype=np.float64)
                steps = np.arange(len(med))
                label = as_text(f"{s.name} · {cond}" if many else cond)
                tint = PALETTE[(i if many else j) % len(PALETTE)]
                meta = {"metric": metric, "setting": s.name, "condition": cond}
                group = f"{s.name}/{cond}"
                fig.add_trace(
                    band(steps, q25, q75, tint, group, label, {"kind": "goal-band"} | meta),
                    1,
                    col,
                )
                fig.add_trace(
                    go.Scatter(
                        x=steps,
                        y=med,
                        mode="lines",
                        line={"color": tint, "dash": DASHES[j % len(DASHES)] if many else "solid"},
                        name=label,
                        legendgroup=group,
                        showlegend=col == 1,
                        hovertemplate=f"{label}<br>step %{{x}}<br>median {as_text(metric)} "
                        "%{y:.4g}<extra></extra>",
                        meta={"kind": "goal-median"} | meta,
                    ),
                    1,
                    col,
                )
        fig.layout[f"xaxis{'' if col == 1 else col}"].title = "step"
    fig.update_layout(
        template=TEMPLATE,
        height=400,
        margin={"l": 60, "r": 20, "t": 40, "b": 50},
        legend={"orientation": "h", "y": -0.2},
    )
    return fig


def _last_table(s: Setting, cond: str) -> tuple[str, dict] | None:
    """The reliability table at the last step it was kept (step, table), if any."""
    tables = _goal(s, cond).get("reliability")
    if not isinstance(tables, dict) or not tables:
        return None
    step = max(tables, key=int)
    return step, tables[step]


def _number(v: Any) -> float:
    return math.nan if v is None else float(v)


def reliability_figure(settings: list[Setting]):
    """The event's observed share against the mean p of each bin of p, at the last step
    each condition kept the table (a reliable p lies on the diagonal); the markers'
    area grows with the cells in the bin. ``meta``: ``kind`` ``reliability`` (with
    ``setting``, ``condition``, ``step``) or ``diagonal``."""
    fig = go.Figure()
    many = len(settings) > 1
    for i, s in enumerate(settings):
        for j, cond in enumerate(s.conditions):
            found = _last_table(s, cond)
            if found is None:
                continue
            step, table = found
            cells = np.asarray(table["cells"], dtype=np.float64)
            label = as_text(f"{s.name} · {cond}" if many else cond)
            fig.add_trace(
                go.Scatter(
                    x=[_number(v) for v in table["mean_p"]],
                    y=[_number(v) for v in table["observed"]],
                    customdata=cells,
                    mode="lines+markers",
                    marker={
                        "size": 6 + 14 * np.sqrt(cells / max(cells.max(), 1.0)),
                        "color": PALETTE[(i if many else j) % len(PALETTE)],
                    },
                    name=f"{label} (step {as_text(step)})",
                    hovertemplate=f"{label}<br>mean p %{{x:.3f}}<br>observed %{{y:.3f}}"
                    "<br>%{customdata:.0f} cells<extra></extra>",
                    meta={"kind": "reliability", "setting": s.name, "condition": cond}
                    | {"step": int(step)},
                )
            )
    fig.add_trace(reference_line([0, 1], [0, 1], "reliable", "diagonal"))
    fig.update_layout(
        template=TEMPLATE,
        height=420,
        margin={"l": 60, "r": 20, "t": 30, "b": 50},
        xaxis={"title": "mean p in the bin", "range": [-0.02, 1.02]},
        yaxis={"title": "share of those cells in the set", "range": [-0.02, 1.02]},
    )
    return fig


def reliability_table(settings: list[Setting]) -> str:
    """Per setting and condition, at the last step it was kept, each bin of p: its
    cells over all trials, their mean p and the share the event held at."""
    rows = []
    for s in settings:
        for cond in s.conditions:
            found = _last_table(s, cond)
            if found is None:
                continue
            step, table = found
            bins = len(table["cells"])
            for k, (n, p, seen) in enumerate(
                zip(table["cells"], table["mean_p"], table["observed"], strict=True)
            ):
                p, seen = _number(p), _number(seen)
                rows.append(
                    [
                        s.name,
                        cond,
                        step,
                        f"{k / bins:.1f}–{(k + 1) / bins:.1f}",
                        int(n),
                        "" if math.isnan(p) else f"{p:.3f}",
                        "" if math.isnan(seen) else f"{seen:.3f}",
                    ]
                )
    head = ["setting", "condition", "step", "p", "cells", "mean p", "observed"]
    return grid_table(head, rows)


def _estimate_row(s: Setting, cond: str, est: dict, trial: Any) -> list[Any]:
    return [s.name, cond, trial, est["goal"], describe_estimate(est)]


def estimates_table(settings: list[Setting]) -> str:
    """What the representative trial's goal maps say at the end, per condition."""
    rows = []
    for s in settings:
        maps = s.summary.get("maps")
        goal = maps.get("goal") if isinstance(maps, dict) else None
        for cond, est in (goal or {}).items():
            rows.append(_estimate_row(s, cond, est, maps.get("trial")))
    if not rows:
        return ""
    return grid_table(["setting", "condition", "trial", "goal", "at the end"], rows)


def goal_section(settings: list[Setting]) -> Section | None:
    """The report's goal section, or None where no setting has a goal."""
    if not goal_metrics(settings):
        return None
    goals = sorted({str(s.summary["config"]["mission"].get("goal", "?")) for s in settings})
    sec = Section("Goal", "goal")
    sec.parts += [
        f"<p class='note'>Goal {html.escape(', '.join(goals))}: each metric's median over "
        "trials at every step, with the 25–75 % band. A level set's p is the probability "
        "of the event at a cell; misclassified: p on the wrong side of 0.5; uncertain: "
        "0.05 &lt; p &lt; 0.95. An extreme's estimate is the cell where φ̂'s mean is "
        "highest (or lowest); regret is the truth given up there.</p>",
        figure_html(goal_figure(settings), "fig-goal"),
    ]
    if any(_last_table(s, c) for s in settings for c in s.conditions):
        sec.parts += [
            "<h3>Reliability of p</h3><p class='note'>Among the cells given p in each "
            "tenth of [0, 1] (all trials, at the last step the table was kept), the share "
            "where the event held: a reliable p lies on the diagonal.</p>",
            figure_html(reliability_figure(settings), "fig-reliability"),
            "<details><summary>the table</summary>",
            reliability_table(settings),
            "</details>",
        ]
    table = estimates_table(settings)
    if table:
        sec.parts += ["<h3>The maps' trial at the end</h3>", table]
    return sec

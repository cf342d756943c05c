"""From finished units to tables: the tidy per-step frame and each setting's summary."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from aslap.config import to_dict
from aslap.sweep.spec import Setting, label
from aslap.sweep.summary import summarise

Done = dict[tuple[str, int], dict[str, Any]]


CURVES = ("mse", "coverage95", "z2")


def setting_frame(setting: Setting, done: Done) -> pd.DataFrame:
    """Columns ``condition, trial, step, mse, coverage95, z2`` of one setting's finished
    trials (with a budget ``distance_m``, with a goal its metrics), sorted by condition
    (in the setting's order), trial and step."""
    frames = []
    for k in range(setting.config.trials):
        res = done.get((setting.key, k))
        if res is None:
            continue
        for cond in setting.config.conditions:
            curves = {c: np.asarray(res[cond][c], dtype=np.float64) for c in CURVES}
            if "distance" in res[cond]:  # a budget: the team's mean distance by each step
                curves["distance_m"] = np.asarray(res[cond]["distance"], dtype=np.float64)
            for name, curve in res[cond].get("goal", {}).items():  # a goal's metrics
                curves[name] = np.asarray(curve, dtype=np.float64)
            steps = np.arange(len(curves["mse"]))
            frames.append(pd.DataFrame({"condition": cond, "trial": k, "step": steps, **curves}))
    if not frames:
        return pd.DataFrame(columns=["condition", "trial", "step", *CURVES])
    df = pd.concat(frames, ignore_index=True)
    order = {c: i for i, c in enumerate(setting.config.conditions)}
    return df.sort_values(
        ["condition", "trial", "step"],
        key=lambda c: c.map(order) if c.name == "condition" else c,
    ).reset_index(drop=True)


def setting_summary(
    setting: Setting, df: pd.DataFrame, done: Done, info: dict[str, Any]
) -> dict[str, Any]:
    """Per condition the MSE quantiles and the median 95 % coverage over steps and the
    median distinct cells, with the oracle floor, the world, the resolved configuration
    and the trials done."""
    summary: dict[str, Any] = dict(summarise(df)) if len(df) else {}
    coverage = summarise(df, "coverage95") if len(df) else {}
    trials = [k for k in range(setting.config.trials) if (setting.key, k) in done]
    for cond in setting.config.conditions:
        if cond in summary:
            cells = [done[(setting.key, k)][cond]["distinct_cells"] for k in trials]
            summary[cond]["coverage95_median"] = coverage[cond]["median"]
            summary[cond]["distinct_cells_median"] = float(np.median(cells))
    if setting.config.mission.has_budget and trials:
        for cond in setting.config.conditions:
            if cond in summary:
                summary[cond]["budget"] = budget_summary(
                    df[df.condition == cond], [done[(setting.key, k)][cond] for k in trials]
                )
    if setting.config.mission.goal != "map" and trials:
        for cond in setting.config.conditions:
            if cond in summary:
                units = [done[(setting.key, k)][cond] for k in trials]
                summary[cond]["goal"] = goal_summary(df[df.condition == cond], units)
    summary["oracle_floor"] = info["oracle_floor"]
    summary["world"] = info["world"]
    summary["config"] = to_dict(setting.config)
    summary["trials_done"] = int(df.trial.nunique()) if len(df) else 0
    return summary


def assemble(
    settings: list[Setting], done: Done, info: dict[str, dict[str, Any]]
) -> tuple[pd.DataFrame, dict[str, dict[str, Any]]]:
    """The tidy frame of every setting (its key, name and swept parameters as columns)
    and the summaries by setting key."""
    tidy, summaries = [], {}
    for s in settings:
        df = setting_frame(s, done)
        summaries[s.key] = setting_summary(s, df, done, info[s.key])
        tidy.append(
            df.assign(setting=s.key, name=s.name, **{k: label(v) for k, v in s.params.items()})
        )
    mse = pd.concat(tidy, ignore_index=True) if tidy else pd.DataFrame()
    return mse, summaries


def goal_summary(df: pd.DataFrame, units: list[dict[str, Any]]) -> dict[str, Any]:
    """A goal's summary for one condition: each metric's quantiles over trials at every
    step (``median``, ``q25``, ``q75``), and for a level set p's reliability table at
    each step it was kept: per bin of p the cells, their mean p and the share of them
    the event holds at (None for an empty bin), over all cells and trials."""
    names = list(units[0].get("goal", {})) if units else []
    out: dict[str, Any] = {
        name: next(iter(summarise(df.assign(condition="x"), name).values())) for name in names
    }
    if units and "reliability" in units[0]:
        table = {}
        for step in units[0]["reliability"]:
            sums = np.sum([np.asarray(u["reliability"][step]) for u in units], axis=0)
            cells = sums[:, 0]
            some = cells > 0
            share = np.divide(
                sums[:, 1:], cells[:, None], out=np.zeros_like(sums[:, 1:]), where=some[:, None]
            )
            table[step] = {
                "cells": cells.astype(int).tolist(),
                "mean_p": [float(v) if k else None for v, k in zip(share[:, 0], some, strict=True)],
                "observed": [
                    float(v) if k else None for v, k in zip(share[:, 1], some, strict=True)
                ],
            }
        out["reliability"] = table
    return out


#: Spacing of the distance axis of the MSE-over-distance curves, metres.
DISTANCE_STEP = 10.0


def budget_summary(df: pd.DataFrame, units: list[dict[str, Any]]) -> dict[str, Any]:
    """A budgeted condition's summary: the share of robots (and of missions, all their
    robots) that ended on their recovery cells, each robot's median distance, the MSE
    at mission end (median, 25/75 %), and the MSE and the 95 % coverage against the
    team's mean distance travelled (each mission's curve read at every DISTANCE_STEP
    metres up to where it ended, then quantiles over the missions still going)."""
    home = np.array([u["ended_home"] for u in units], dtype=bool)  # (trials, N)
    robot = np.array([u["robot_distance"] for u in units])
    end = df.groupby("trial")["mse"].last().to_numpy()
    axis = np.arange(0.0, float(df["distance_m"].max()) + DISTANCE_STEP, DISTANCE_STEP)
    mse, going = _by_distance(df, "mse", axis)
    coverage, _ = _by_distance(df, "coverage95", axis)
    keep = going > 0
    return {
        "ended_home_share": float(home.mean()),
        "missions_ended_home_share": float(home.all(axis=1).mean()),
        "robot_distance_median": np.median(robot, axis=0).tolist(),
        "mse_at_end": {
            "median": float(np.median(end)),
            "q25": float(np.quantile(end, 0.25)),
            "q75": float(np.quantile(end, 0.75)),
        },
        "mse_by_distance": {
            "distance_m": axis[keep].tolist(),
            "missions": going[keep].tolist(),
            **{k: v[keep].tolist() for k, v in mse.items()},
        },
        "coverage95_by_distance": {
            "distance_m": axis[keep].tolist(),
            "median": coverage["median"][keep].tolist(),
        },
    }


def _by_distance(
    df: pd.DataFrame, column: str, axis: np.ndarray
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Quantiles (``q25``, ``median``, ``q75``) over missions of ``column`` once the
    team has covered each distance of ``axis`` (its value at the last step at or below
    it; NaN past a mission's end), and how many missions are still going there."""
    rows = []
    for _, g in df.groupby("trial"):
        d, v = g["distance_m"].to_numpy(), g[column].to_numpy()
        idx = np.searchsorted(d, axis, side="right") - 1
        rows.append(np.where(axis <= d[-1], v[np.maximum(idx, 0)], np.nan))
    curves = np.array(rows)
    going = np.isfinite(curves).sum(axis=0)
    q = np.full((3, len(axis)), np.nan)
    some = going > 0
    q[:, some] = np.nanquantile(curves[:, some], [0.25, 0.5, 0.75], axis=0)
    return {"q25": q[0], "median": q[1], "q75": q[2]}, going

"""Summaries of many missions' curves: quantiles over trials at every step."""

from __future__ import annotations

import pandas as pd


def summarise(frame: pd.DataFrame, column: str = "mse") -> dict[str, dict[str, list[float]]]:
    """Median and 25/75 % quantiles of ``column`` over trials, per condition and step.

    ``frame`` has columns ``condition, trial, step`` and ``column``; conditions keep
    their order of first appearance.
    """
    out = {}
    for cond, df in frame.groupby("condition", sort=False):
        q = df.groupby("step")[column].quantile([0.25, 0.5, 0.75]).unstack()
        out[str(cond)] = {
            "median": q[0.5].tolist(),
            "q25": q[0.25].tolist(),
            "q75": q[0.75].tolist(),
        }
    return out

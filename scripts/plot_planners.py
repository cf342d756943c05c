"""The planners of a sweep side by side: median MSE (25–75 % band) per condition, and the
median 95 % coverage.

    python scripts/plot_planners.py runs/planners-lh docs/figures/lac-hertel-planners.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

COLOURS = ("tab:grey", "tab:blue", "tab:red", "tab:green", "tab:purple")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--title", default="")
    args = ap.parse_args()
    df = pd.read_parquet(args.folder / "results.parquet")
    summary = json.loads((args.folder / "summary.json").read_text())
    floor = summary["settings"][0]["summary"]["oracle_floor"]
    names = list(dict.fromkeys(df["name"]))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), constrained_layout=True)
    labels = {"correlation": "with h_s", "independent": "without h_s"}
    for ax, cond in zip(axes[:2], ("correlation", "independent"), strict=True):
        for name, colour in zip(names, COLOURS, strict=False):
            sub = df[(df.name == name) & (df.condition == cond)]
            q = sub.groupby("step")["mse"].quantile([0.25, 0.5, 0.75]).unstack()
            ax.plot(q.index, q[0.5], color=colour, label=name.removeprefix("planner-"))
            ax.fill_between(q.index, q[0.25], q[0.75], color=colour, alpha=0.15, lw=0)
            if cond == "correlation":
                cov = sub.groupby("step")["coverage95"].median()
                axes[2].plot(cov.index, cov, color=colour, label=name.removeprefix("planner-"))
            if cond == "independent":
                cov = sub.groupby("step")["coverage95"].median()
                axes[2].plot(cov.index, cov, color=colour, ls="--")
        ax.axhline(floor, color="k", ls=":", lw=1, label="oracle floor")
        ax.set_title(f"MSE of φ̂, {labels[cond]}")
        ax.set_xlabel("time step t")
        ax.set_ylabel("MSE (normalised units²)")
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    axes[2].axhline(0.95, color="k", ls=":", lw=1)
    axes[2].set_ylim(0.8, 1.0)
    axes[2].set_title("median 95 % coverage (dashed: without h_s)")
    axes[2].set_xlabel("time step t")
    axes[2].legend(fontsize=8, loc="lower right")
    if args.title:
        fig.suptitle(args.title)
    fig.savefig(args.out, dpi=110)


if __name__ == "__main__":
    main()

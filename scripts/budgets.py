"""The budgets sweep (docs/sweeps/budgets-lac-hertel.toml): each method's MSE at mission
end and over the distance travelled, with paired comparisons on the same trials.

    python scripts/budgets.py RUN [--baseline lookahead/plan] [--figure PNG]

RUN is the sweep's output folder. Per budget, for every method (planner and budget
rule): the median MSE at mission end (25–75 %), the share of robots and of missions
that ended on their recovery cells, the median distance per robot; then every other
method against the baseline: the median of the paired differences of the MSE at
mission end (method − baseline; negative: the method is better) with a 95 %
percentile-bootstrap interval over trials (2 000 resamples, seeded) and the share of
trials where it is better. ``--figure``: the median MSE against the team's mean
distance travelled, with the 25–75 % band, one panel per budget, as far as at least half
the missions are still going.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

RESAMPLES = 2000


def bootstrap_median(d: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float]:
    idx = rng.integers(0, len(d), size=(RESAMPLES, len(d)))
    meds = np.median(d[idx], axis=1)
    return float(np.median(d)), float(np.percentile(meds, 2.5)), float(np.percentile(meds, 97.5))


def load(run: Path) -> tuple[pd.DataFrame, dict[str, dict]]:
    """The tidy frame (with each setting's budget, planner and rule) and the settings'
    summaries by name."""
    df = pd.read_parquet(run / "results.parquet")
    doc = json.loads((run / "summary.json").read_text())
    summaries = {s["name"]: s for s in doc["settings"]}
    meta = {
        n: (
            float(s["summary"]["config"]["mission"]["budget"]),
            f"{s['summary']['config']['mission']['planner']}/"
            f"{s['summary']['config']['mission']['budget_rule']}",
        )
        for n, s in summaries.items()
    }
    df["budget"] = df["name"].map(lambda n: meta[n][0])
    df["method"] = df["name"].map(lambda n: meta[n][1])
    return df, summaries


def table(df: pd.DataFrame, summaries: dict, baseline: str, rng: np.random.Generator) -> None:
    cond = df["condition"].iloc[0]
    for budget, g in df[df.condition == cond].groupby("budget"):
        print(f"\n### budget {budget:.0f} m ({cond})\n")
        print(
            "| method | MSE at mission end, median (25–75 %) | robots home | missions home "
            "| distance per robot, median |"
        )
        print("|---|---|---:|---:|---|")
        end = {m: h.groupby("trial")["mse"].last() for m, h in g.groupby("method")}
        for method, h in g.groupby("method"):
            name = h["name"].iloc[0]
            b = summaries[name]["summary"][cond]["budget"]
            e = end[method]
            dist = " / ".join(f"{d:.0f}" for d in b["robot_distance_median"])
            print(
                f"| {method} | {e.median():.5f} ({e.quantile(0.25):.5f}–{e.quantile(0.75):.5f})"
                f" | {b['ended_home_share']:.0%} | {b['missions_ended_home_share']:.0%} "
                f"| {dist} m |"
            )
        print(f"\nPaired differences of the MSE at mission end against {baseline}:\n")
        print("| method | median difference [95 % CI] | better in |")
        print("|---|---|---:|")
        base = end[baseline]
        for method, e in end.items():
            if method == baseline:
                continue
            common = base.index.intersection(e.index)
            d = (e.loc[common] - base.loc[common]).to_numpy()
            med, lo, hi = bootstrap_median(d, rng)
            print(f"| {method} | {med:+.5f} [{lo:+.5f}, {hi:+.5f}] | {np.mean(d < 0):.0%} |")


def figure(summaries: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs: dict[float, list[tuple[str, dict]]] = {}
    for s in summaries.values():
        m = s["summary"]["config"]["mission"]
        cond = s["summary"]["config"]["conditions"][0]
        runs.setdefault(float(m["budget"]), []).append(
            (f"{m['planner']}, {m['budget_rule']}", s["summary"][cond]["budget"])
        )
    budgets = sorted(runs)
    fig, axes = plt.subplots(1, len(budgets), figsize=(4.2 * len(budgets), 3.6), sharey=True)
    for ax, budget in zip(np.atleast_1d(axes), budgets, strict=True):
        for label, b in sorted(runs[budget]):
            c = {k: np.asarray(v) for k, v in b["mse_by_distance"].items()}
            # Only where at least half the missions are still going.
            keep = c["missions"] >= 0.5 * c["missions"].max()
            d = c["distance_m"][keep]
            line = ax.plot(d, c["median"][keep], label=label)[0]
            ax.fill_between(d, c["q25"][keep], c["q75"][keep], color=line.get_color(), alpha=0.08)
        ax.set_title(f"budget {budget:.0f} m per boat")
        ax.set_xlabel("team's mean distance travelled (m)")
        ax.set_yscale("log")
    np.atleast_1d(axes)[0].set_ylabel("MSE of φ̂ (median, 25–75 %)")
    np.atleast_1d(axes)[-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--baseline", default="lookahead/plan")
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    df, summaries = load(args.run)
    table(df, summaries, args.baseline, np.random.default_rng(args.seed))
    if args.figure is not None:
        figure(summaries, args.figure)
        print(f"\nwrote {args.figure}")


if __name__ == "__main__":
    main()

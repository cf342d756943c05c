"""Paired comparisons of the settings of a sweep: the same trials (same starts, same
sensor noise) under each setting, so differences are taken trial by trial.

    python scripts/compare.py runs/planners-lh [--baseline paper] [--steps 25,75,150]

Prints, per condition: each setting's median MSE (and its ratio to the oracle floor,
final/initial ratio, median 95 % coverage) at the steps; then, for every setting against
the baseline, the median of the paired differences (setting − baseline) with a 95 %
percentile-bootstrap interval over trials (2 000 resamples, seeded) and the share of
trials where the setting is better; then the h_s benefit of every setting (independent −
correlation, paired).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

RESAMPLES = 2000


def bootstrap_median(d: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float]:
    """Median of ``d`` and a 95 % percentile-bootstrap interval."""
    idx = rng.integers(0, len(d), size=(RESAMPLES, len(d)))
    meds = np.median(d[idx], axis=1)
    return float(np.median(d)), float(np.percentile(meds, 2.5)), float(np.percentile(meds, 97.5))


def wide(df: pd.DataFrame, column: str = "mse") -> dict[tuple[str, str], pd.DataFrame]:
    """(setting name, condition) → trials × steps table of ``column``."""
    return {
        key: g.pivot(index="trial", columns="step", values=column)
        for key, g in df.groupby(["name", "condition"], sort=False)
    }


def fmt(x: float) -> str:
    return f"{x:.4f}" if abs(x) >= 1e-4 or x == 0 else f"{x:.1e}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--baseline", default=None, help="setting name (default: the first)")
    ap.add_argument("--steps", default="25,75,150")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    df = pd.read_parquet(args.folder / "results.parquet")
    summary = json.loads((args.folder / "summary.json").read_text())
    floors = {s["name"]: s["summary"]["oracle_floor"] for s in summary.get("settings", [])} or {
        "base": summary["oracle_floor"]
    }
    names = list(dict.fromkeys(df["name"]))
    base = args.baseline or names[0]
    steps = [int(s) for s in args.steps.split(",")]
    mse, cov = wide(df), wide(df, "coverage95")
    rng = np.random.default_rng(args.seed)
    conditions = list(dict.fromkeys(df["condition"]))
    for cond in conditions:
        print(f"\n### {cond}: median MSE (× oracle floor), final/initial, median 95 % coverage\n")
        print("| setting | " + " | ".join(f"step {t}" for t in steps) + " | final/initial |")
        print("|---|" + "---:|" * (len(steps) + 1))
        for name in names:
            m, c = mse[(name, cond)], cov[(name, cond)]
            cells = [
                f"{fmt(m[t].median())} ({m[t].median() / floors[name]:.2f}×, {c[t].median():.2f})"
                for t in steps
            ]
            ratio = (m.iloc[:, -1] / m.iloc[:, 0]).median()
            print(f"| {name} | " + " | ".join(cells) + f" | {ratio:.3f} |")
        print(f"\nPaired differences against {base} (setting − {base}; negative: better):\n")
        print("| setting | " + " | ".join(f"step {t}" for t in steps) + " |")
        print("|---|" + "---|" * len(steps))
        for name in names:
            if name == base:
                continue
            a, b = mse[(base, cond)], mse[(name, cond)]
            common = a.index.intersection(b.index)
            cells = []
            for t in steps:
                d = (b.loc[common, t] - a.loc[common, t]).to_numpy()
                med, lo, hi = bootstrap_median(d, rng)
                cells.append(f"{fmt(med)} [{fmt(lo)}, {fmt(hi)}], better in {np.mean(d < 0):.0%}")
            print(f"| {name} | " + " | ".join(cells) + " |")
    if {"correlation", "independent"} <= set(conditions):
        print("\n### h_s benefit per setting (independent − correlation, paired)\n")
        print("| setting | " + " | ".join(f"step {t}" for t in steps) + " |")
        print("|---|" + "---|" * len(steps))
        for name in names:
            a, b = mse[(name, "correlation")], mse[(name, "independent")]
            common = a.index.intersection(b.index)
            cells = []
            for t in steps:
                med, lo, hi = bootstrap_median(
                    (b.loc[common, t] - a.loc[common, t]).to_numpy(), rng
                )
                cells.append(f"{fmt(med)} [{fmt(lo)}, {fmt(hi)}]")
            print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

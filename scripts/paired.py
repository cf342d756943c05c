"""Two runs of one experiment setting, compared trial by trial: how far a change that
is allowed to change missions (another tie rule, another order of the GP algebra)
moved the results.

    python scripts/paired.py REF NEW [--steps 25,75,150] [--share 0.01]

REF and NEW are ``aslap experiment`` output folders of the same setting (same trials,
starts and noise). Per condition and step, and for the MSE averaged over every step:
the number of trials whose curves differ at all, and the mean paired difference
(NEW − REF) with a 95 % percentile-bootstrap interval over trials (2 000 resamples,
seeded), in absolute terms and as a share of the oracle floor. Exits 1 when an interval
reaches outside ±``--share`` of the floor (default 1 %, the bound of issue 18).

The mean, not the median, of the differences: where most trials are unchanged the
median is 0 whatever the changed ones did.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

RESAMPLES = 2000


def bootstrap_mean(d: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float]:
    """Mean of ``d`` and its 95 % percentile-bootstrap interval."""
    idx = rng.integers(0, len(d), size=(RESAMPLES, len(d)))
    means = d[idx].mean(axis=1)
    return float(d.mean()), float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def curves(folder: Path) -> dict[str, pd.DataFrame]:
    """condition → trials × steps table of the MSE."""
    df = pd.read_csv(folder / "mse.csv")
    return {
        c: g.pivot(index="trial", columns="step", values="mse") for c, g in df.groupby("condition")
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ref", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--steps", default="25,75,150")
    ap.add_argument("--share", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    floor = json.loads((args.ref / "summary.json").read_text())["oracle_floor"]
    ref, new = curves(args.ref), curves(args.new)
    rng = np.random.default_rng(args.seed)
    steps = [int(s) for s in args.steps.split(",")]
    worst = 0.0
    print(f"oracle floor {floor:.6g}; NEW − REF, mean over trials [95 % bootstrap]\n")
    print("| condition | at | trials changed | mean difference | share of the floor |")
    print("|---|---|---:|---:|---:|")
    for cond in ref:
        a, b = ref[cond], new[cond]
        if not a.index.equals(b.index) or not a.columns.equals(b.columns):
            print(f"error: {cond}: the runs have other trials or steps", file=sys.stderr)
            return 2
        changed = (a != b).any(axis=1)
        rows = [(f"step {t}", a[t], b[t]) for t in steps]
        rows.append(("mean of steps", a.mean(axis=1), b.mean(axis=1)))
        for label, x, y in rows:
            d = (y - x).to_numpy()
            m, lo, hi = bootstrap_mean(d, rng)
            worst = max(worst, abs(lo) / floor, abs(hi) / floor)
            print(
                f"| {cond} | {label} | {int((d != 0).sum())} of {len(d)} | "
                f"{m:+.2e} [{lo:+.2e}, {hi:+.2e}] | "
                f"{m / floor:+.2%} [{lo / floor:+.2%}, {hi / floor:+.2%}] |"
            )
        print(f"| {cond} | any step | {int(changed.sum())} of {len(changed)} | | |")
    print(f"\nlargest interval end: {worst:.2%} of the floor (bound ±{args.share:.0%})")
    return 0 if worst <= args.share else 1


if __name__ == "__main__":
    sys.exit(main())

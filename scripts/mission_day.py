"""Issue 26's tables and figure: settings of one or more sweeps on the same trials, each
against a baseline setting, paired trial by trial.

    python scripts/mission_day.py RUN [RUN …] --baseline FOLDER/SETTING … [--figure PNG]

For every setting: the mean MSE at steps 25, 75 and 150, the oracle floor (g of the
true observables: what no observable reading can lower), the 95 % coverage at 75 and
150 (median over trials), and against its baseline the mean paired difference in MSE
(setting − baseline) at each step with a 90 % percentile-bootstrap interval (4 000
resamples, seeded) and the ratio of means. ``--baseline`` pairs
settings by name: ``A=B`` compares setting A with setting B (names as ``RUN/SETTING``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from aslap.errors import InputError  # noqa: E402

RESAMPLES = 4000
STEPS = (25, 75, 150)


def load(folders: list[Path]) -> tuple[pd.DataFrame, dict[str, float]]:
    frames, floors = [], {}
    for f in folders:
        path = f / "results.parquet"
        if not path.is_file():
            raise InputError(f"{f}: no results.parquet (not an aslap experiment folder)")
        df = pd.read_parquet(path)
        for name in df["name"].unique():
            summary = f / str(name) / "summary.json"
            if summary.is_file():
                floors[f"{f.name}/{name}"] = json.loads(summary.read_text())["oracle_floor"]
        df["name"] = f.name + "/" + df["name"].astype(str)
        frames.append(df)
    return pd.concat(frames, ignore_index=True), floors


def table(df: pd.DataFrame, column: str, name: str, cond: str) -> pd.DataFrame:
    g = df[(df["name"] == name) & (df["condition"] == cond)]
    return g.pivot(index="trial", columns="step", values=column)


def interval(d: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float]:
    idx = rng.integers(0, len(d), size=(RESAMPLES, len(d)))
    means = d[idx].mean(axis=1)
    return float(d.mean()), float(np.percentile(means, 5)), float(np.percentile(means, 95))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--baseline", action="append", default=[], metavar="A=B")
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="TEXT",
        help="keep only the settings whose name holds TEXT (repeatable: any of them)",
    )
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        df, floors = load(args.runs)
        pairs = [tuple(p.split("=", 1)) for p in args.baseline]
        names = list(dict.fromkeys(df["name"]))
        if args.only:
            keep = {a for pair in pairs for a in pair}
            names = [n for n in names if n in keep or any(t in n for t in args.only)]
        for a, b in pairs:
            for n in (a, b):
                if n not in names:
                    raise InputError(f"--baseline: no setting {n!r}; settings: {', '.join(names)}")
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    conds = list(dict.fromkeys(df["condition"]))
    print("| setting | condition | mean MSE 25 / 75 / 150 | floor | coverage 75 / 150 |")
    print("|---|---|---|---|---|")
    for name in names:
        for cond in conds:
            m = table(df, "mse", name, cond)
            if m.empty:
                continue
            c = table(df, "coverage95", name, cond)
            means = " / ".join(f"{m[s].mean():.4f}" for s in STEPS)
            cov = " / ".join(f"{c[s].median():.3f}" for s in (75, 150))
            floor = f"{floors[name]:.4f}" if name in floors else "—"
            print(f"| {name} | {cond} | {means} | {floor} | {cov} |")
    if pairs:
        print()
        head = " | ".join(f"step {t}: diff. [90 % CI], ratio" for t in STEPS)
        print(f"| setting − baseline | condition | {head} |")
        print("|---|---|" + "---|" * len(STEPS))
    for a, b in pairs:
        for cond in conds:
            ma, mb = table(df, "mse", a, cond), table(df, "mse", b, cond)
            if ma.empty or mb.empty:
                continue
            common = ma.index.intersection(mb.index)
            cells = []
            for t in STEPS:
                d = (ma.loc[common, t] - mb.loc[common, t]).to_numpy()
                mean, lo, hi = interval(d, rng)
                ratio = ma.loc[common, t].mean() / mb.loc[common, t].mean()
                cells.append(f"{mean:+.4f} [{lo:+.4f}, {hi:+.4f}], {ratio:.2f}")
            print(f"| {a} − {b} | {cond} | {' | '.join(cells)} |")
    if args.figure is not None:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for name in names:
            m = table(df, "mse", name, conds[0])
            c = table(df, "coverage95", name, conds[0])
            if m.empty:
                continue
            axes[0].plot(m.columns, m.mean(axis=0), label=name)
            axes[1].plot(c.columns, c.median(axis=0), label=name)
        axes[0].set(xlabel="step", ylabel="MSE of φ̂ (mean over trials)", yscale="log")
        axes[1].set(xlabel="step", ylabel="95 % coverage (median)", ylim=(0, 1.02))
        axes[1].axhspan(0.85, 0.97, color="0.9")
        axes[0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.figure, dpi=120)
    return 0


if __name__ == "__main__":
    sys.exit(main())

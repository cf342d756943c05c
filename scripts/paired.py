"""Equivalence, not identity: two runs of one experiment setting, the exact path and a
change that may move rounding (a speed-up, another order of the GP algebra), compared
trial by trial (:mod:`aslap.eval.paired`).

    python scripts/paired.py EXACT NEW [--steps 25,75,150] [--margin 0.05]

EXACT and NEW are ``aslap experiment`` output folders of the same setting (same trials,
starts and noise; a sweep's settings are compared setting by setting). For every setting,
condition and step: the trials that changed, the mean paired difference (NEW − EXACT)
with its 90 % percentile-bootstrap interval over trials (4 000 resamples, seeded), as a
share of EXACT's mean MSE there, and a verdict. The change is equivalent when every
interval lies inside ±``--margin`` (5 %: two one-sided tests at 5 %); exit status 0 when
equivalent, 1 when different or inconclusive (run more trials), 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from aslap.errors import InputError
from aslap.eval.paired import markdown, paired_rows, verdict


def results(folder: Path) -> pd.DataFrame:
    path = folder / "results.parquet"
    if not path.is_file():
        raise InputError(f"{folder}: no results.parquet (not an aslap experiment folder)")
    return pd.read_parquet(path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("exact", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--steps", default="25,75,150")
    ap.add_argument("--margin", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        steps = tuple(int(s) for s in args.steps.split(","))
        rows = paired_rows(
            results(args.exact),
            results(args.new),
            steps,
            args.margin,
            np.random.default_rng(args.seed),
        )
    except (InputError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"NEW − EXACT, {args.new} against {args.exact}\n")
    print(markdown(rows, args.margin))
    return 0 if verdict(rows) == "equivalent" else 1


if __name__ == "__main__":
    sys.exit(main())

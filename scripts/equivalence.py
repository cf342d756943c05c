"""Results unchanged: run a fixed set of small experiments and compare them with a
reference run, curve by curve.

    python scripts/equivalence.py run OUT              # run every setting into OUT/<name>
    python scripts/equivalence.py compare REF NEW      # largest |difference| per setting
    python scripts/equivalence.py diff RUN_A RUN_B     # two full runs: values that differ

Every setting is a documented run (docs/results.md, docs/benchmarks.md) cut to a few
trials: each planner on both scenarios, the paper planner's variants, Monte Carlo, the
visit error model, three sensors, two robots per sensor, depth 3, a coarse grid,
another latent and a fit split. ``compare`` prints, for every setting, the largest
absolute difference of ``mse.csv`` and ``calibration.csv`` and exits 1 when one
exceeds ``--tol`` (default 1e-12) by more than the files' rounding (they hold 10
significant digits, so a change far below 1e-12 can flip the last one: such flips are
counted and shown apart) or a file is missing. tests/sim/test_golden.py checks unrounded
curves to 1e-12.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

LH = ["--data", "lac-hertel"]
SETTINGS: dict[str, list[str]] = {
    "syn-paper": ["--planner", "paper", "--trials", "6"],
    "syn-info-gain": ["--planner", "info-gain", "--trials", "6"],
    "syn-lookahead": ["--planner", "lookahead", "--trials", "6"],
    "lh-paper": [*LH, "--planner", "paper", "--trials", "6"],
    "lh-info-gain": [*LH, "--planner", "info-gain", "--trials", "6"],
    "lh-lookahead": [*LH, "--planner", "lookahead", "--trials", "6"],
    "lh-paper-epistemic-seq": [
        *LH,
        "--planner",
        "paper",
        "--objective",
        "epistemic",
        "--team-update",
        "sequential",
        "--trials",
        "4",
    ],
    "lh-paper-mc": [*LH, "--planner", "paper", "--propagation", "monte-carlo", "--trials", "3"],
    "lh-visit": [*LH, "--pseudo-errors", "visit", "--trials", "4"],
    "lh-3sensors": [*LH, "--observables", "temp_c,ph,spcond_u", "--trials", "3"],
    "lh-2robots": [*LH, "--robots-per-sensor", "2", "--trials", "3"],
    "lh-depth3": [*LH, "--lookahead-depth", "3", "--trials", "3"],
    "lh-coarse": [*LH, "--grid", "10x13", "--trials", "4"],
    "lh-odo": [*LH, "--latent", "odo_m", "--trials", "3"],
    "lh-fit-legs": [*LH, "--planner", "paper", "--fit-split", "legs", "--trials", "4"],
}
FILES = ("mse.csv", "calibration.csv")


def run(out: Path, only: list[str]) -> None:
    for name, args in SETTINGS.items():
        if only and name not in only:
            continue
        cmd = [sys.executable, "-m", "aslap", "experiment", *args, "--out", str(out / name)]
        print(" ".join(cmd[2:]), flush=True)
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def compare(ref: Path, new: Path, tol: float) -> int:
    worst = 0.0
    bad = 0
    for name in SETTINGS:
        for f in FILES:
            a, b = ref / name / f, new / name / f
            if not a.exists() or not b.exists():
                print(f"{name}/{f}: missing in {'reference' if not a.exists() else 'new run'}")
                bad += 1
                continue
            x, y = pd.read_csv(a), pd.read_csv(b)
            if list(x.columns) != list(y.columns) or len(x) != len(y):
                print(f"{name}/{f}: other columns or rows")
                bad += 1
                continue
            num = x.select_dtypes("number").columns
            same_keys = all((x[c] == y[c]).all() for c in x.columns if c not in num)
            a, b = x[num].to_numpy(np.float64), y[num].to_numpy(np.float64)
            diff = np.abs(a - b)
            d = float(diff.max())
            worst = max(worst, d)
            # The CSVs hold 10 significant digits: a change below 1e-12 can still move
            # the last one. One unit there is rounding, and counted apart.
            with np.errstate(divide="ignore"):
                unit = 10.0 ** (np.floor(np.log10(np.maximum(np.abs(a), 1e-300))) - 9)
            rounding = int(((diff > tol) & (diff <= 1.0001 * unit)).sum())
            real = diff > np.maximum(tol, 1.0001 * unit)
            flag = "" if not real.any() and same_keys else "   <-- differs"
            bad += bool(flag)
            note = f", {rounding} last-digit rounding flips" if rounding else ""
            print(f"{name}/{f}: max |difference| {d:.3g}{note}{flag}")
    print(f"largest difference {worst:.3g} (tolerance {tol:g}); {bad} problems")
    return 1 if bad else 0


def diff(a: Path, b: Path) -> int:
    """Two run folders' ``mse.csv`` and ``calibration.csv``, value by value."""
    differ = 0
    for f in FILES:
        x, y = pd.read_csv(a / f), pd.read_csv(b / f)
        if list(x.columns) != list(y.columns) or len(x) != len(y):
            print(f"{f}: other columns or rows")
            return 1
        num = x.select_dtypes("number").columns
        d = np.abs(x[num].to_numpy(np.float64) - y[num].to_numpy(np.float64))
        n = int((d > 0).sum())
        differ += n
        print(f"{f}: {n} of {d.size} values differ, largest |difference| {float(d.max()):.3g}")
    return 1 if differ else 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("out", type=Path)
    r.add_argument("--only", nargs="*", default=[])
    c = sub.add_parser("compare")
    c.add_argument("ref", type=Path)
    c.add_argument("new", type=Path)
    c.add_argument("--tol", type=float, default=1e-12)
    d = sub.add_parser("diff")
    d.add_argument("a", type=Path)
    d.add_argument("b", type=Path)
    a = p.parse_args()
    if a.cmd == "diff":
        return diff(a.a, a.b)
    if a.cmd == "run":
        run(a.out, a.only)
        return 0
    return compare(a.ref, a.new, a.tol)


if __name__ == "__main__":
    sys.exit(main())

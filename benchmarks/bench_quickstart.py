"""Benchmark: the README's first command once installed, timed part by part.

    python benchmarks/bench_quickstart.py              # the default scenario and planner
    python benchmarks/bench_quickstart.py --runs 3     # the median of three

Runs ``aslap experiment --out OUT`` then ``aslap report OUT`` (the quick start without
the install) in a fresh temporary folder, as subprocesses, and prints each command's wall
time and their sum; with ``--runs`` > 1 the median of each.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def timed(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "aslap", *args], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--data", default="synthetic")
    args = ap.parse_args()
    print(f"cores: {os.cpu_count()}, data: {args.data}")
    exp, rep = [], []
    for _ in range(args.runs):
        with tempfile.TemporaryDirectory() as tmp:
            out = str(Path(tmp) / "quickstart")
            exp.append(timed(["experiment", "--data", args.data, "--out", out]))
            rep.append(timed(["report", out]))
    e, r = statistics.median(exp), statistics.median(rep)
    print(f"aslap experiment: {e:.1f} s, aslap report: {r:.1f} s, quick start: {e + r:.1f} s")


if __name__ == "__main__":
    main()

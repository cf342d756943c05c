"""The README's mission figures: one mission from the centre of Lac Hertel, with and
without h_s, for the paper's planner moving one robot after another (the contrast of
the paper's Fig. 5) and for the default planner.

    python scripts/mission_figures.py [--data lac-hertel] [--out docs/figures]

Runs ``aslap simulate`` four times and copies each ``mission.png`` to
``OUT/lac-hertel-mission[-sequential]-{correlation,independent}.png``.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

SEQUENTIAL = ["--planner", "paper", "--team-update", "sequential"]
FIGURES = {
    "lac-hertel-mission-sequential-correlation": SEQUENTIAL,
    "lac-hertel-mission-sequential-independent": [*SEQUENTIAL, "--no-correlation"],
    "lac-hertel-mission-correlation": [],
    "lac-hertel-mission-independent": ["--no-correlation"],
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="lac-hertel")
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name, options in FIGURES.items():
            run = Path(tmp) / name
            cmd = [sys.executable, "-m", "aslap", "simulate", "--data", args.data, *options]
            subprocess.run([*cmd, "--out", str(run)], check=True)
            shutil.copyfile(run / "mission.png", args.out / f"{name}.png")
            print(f"wrote {args.out / f'{name}.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

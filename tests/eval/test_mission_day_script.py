"""scripts/mission_day.py as a command: the paired difference and ratio it prints are
the trials' own, and a folder that is not a run gets one error line and exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

SCRIPT = Path(__file__).parents[2] / "scripts" / "mission_day.py"


def fake_run(folder: Path, settings: dict[str, np.ndarray]) -> None:
    """An experiment folder: per setting, MSE (trials, 151) and coverage 0.9."""
    rows = []
    for name, mse in settings.items():
        (folder / name).mkdir(parents=True)
        (folder / name / "summary.json").write_text(json.dumps({"oracle_floor": 0.01}))
        for k, curve in enumerate(mse):
            for t, v in enumerate(curve):
                rows.append((name, "correlation", k, t, float(v), 0.9))
    cols = ["name", "condition", "trial", "step", "mse", "coverage95"]
    pd.DataFrame(rows, columns=cols).to_parquet(folder / "results.parquet")


def test_paired_difference_and_ratio_are_the_trials(tmp_path):
    rng = np.random.default_rng(3)
    base = rng.uniform(0.05, 0.1, size=(30, 151))
    new = base * 0.25
    fake_run(tmp_path / "run", {"k0": base, "k10": new})
    out = subprocess.run(
        [sys.executable, str(SCRIPT), str(tmp_path / "run"), "--baseline", "run/k10=run/k0"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    line = next(x for x in out.splitlines() if x.startswith("| run/k10 − run/k0"))
    d150 = (new[:, 150] - base[:, 150]).mean()
    assert f"{d150:+.4f}" in line
    assert line.rstrip(" |").endswith("0.25")
    assert "| 0.0100 |" in out  # the floor, from the setting's summary


def test_a_folder_that_is_not_a_run_is_one_error(tmp_path):
    got = subprocess.run(
        [sys.executable, str(SCRIPT), str(tmp_path)], capture_output=True, text=True
    )
    assert got.returncode == 2
    assert got.stderr.strip().count("\n") == 0 and got.stderr.startswith("error: ")
    assert "Traceback" not in got.stderr

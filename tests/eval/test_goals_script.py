"""scripts/goals.py as a command, on sweep folders written by hand: the ratio of means and
its verdict are the trials' own (closed form where the goal's planner does a fixed share
of the map planner's), the reliability check names the decile off by more than 0.05, and
bad input is one error line and exit 2."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

SCRIPT = Path(__file__).parents[2] / "scripts" / "goals.py"
LEVEL = ("misclassified_share", "uncertain_share", "brier")
EXTREME = ("location_error_m", "regret")
STEPS = 101  # steps 0..100
CENTRES = (np.arange(10) + 0.5) / 10


def calibrated(cells: int = 1000) -> dict:
    """A reliability table whose every decile's observed share is its mean p."""
    return {"cells": [cells] * 10, "mean_p": CENTRES.tolist(), "observed": CENTRES.tolist()}


def write_setting(
    run: Path, goal: str, plan_for: str, curves: np.ndarray, mse: np.ndarray, rel=None
) -> dict:
    """One setting's folder: goal.csv with ``curves`` (trials, steps) as every metric of
    the goal, mse.csv, summary.json (reliability ``rel`` at steps 25/75/100); returns its
    entry of the sweep's summary.json."""
    name = f"goal-{goal.replace(':', '-')}_plan_for-{plan_for}"
    folder = run / name
    folder.mkdir(parents=True)
    metrics = EXTREME if goal in ("max", "min") else LEVEL
    trials, steps = np.meshgrid(np.arange(len(curves)), np.arange(curves.shape[1]), indexing="ij")
    base = {"condition": "correlation", "trial": trials.ravel(), "step": steps.ravel()}
    pd.DataFrame({**base, **{m: curves.ravel() for m in metrics}}).to_csv(
        folder / "goal.csv", index=False
    )
    pd.DataFrame({**base, "mse": mse.ravel()}).to_csv(folder / "mse.csv", index=False)
    config = {
        "scenario": {"data": run.name, "seed": 0},
        "mission": {"horizon": STEPS - 1, "goal": goal, "plan_for": plan_for},
        "trials": len(curves),
        "conditions": ["correlation"],
    }
    summary = {"config": config, "correlation": {"goal": {}}}
    if metrics is LEVEL:
        table = rel or calibrated()
        summary["correlation"]["goal"]["reliability"] = {t: table for t in ("25", "75", "100")}
    (folder / "summary.json").write_text(json.dumps(summary))
    params = {"mission.goal": goal, "mission.plan_for": plan_for}
    return {"name": name, "params": params, "summary": summary}


def write_run(run: Path, ratios: dict[str, float], trials: int = 40, rel=None) -> np.ndarray:
    """A sweep whose goal's planner does ``ratios[goal]`` × the map planner's metrics on
    every trial and step, and 1.2 × its MSE; returns the map planner's curves."""
    rng = np.random.default_rng(1)
    base = rng.uniform(0.05, 0.4, size=(trials, STEPS))
    mse = rng.uniform(0.01, 0.02, size=(trials, STEPS))
    settings = []
    for goal, r in ratios.items():
        settings.append(write_setting(run, goal, "goal", base * r, mse * 1.2, rel))
        settings.append(write_setting(run, goal, "map", base, mse, rel))
    (run / "summary.json").write_text(json.dumps({"settings": settings}))
    return base


def goals(*args: str | Path, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True, check=check
    )


def target_line(out: str, goal: str) -> str:
    return next(x for x in out.splitlines() if x.startswith(f"| lake-a | {goal} | correlation"))


def test_constant_ratio_is_the_ratio_and_its_interval_holds_it(tmp_path):
    """Goal's planner at 0.5 × the map planner's on every trial: every resample's ratio of
    means is 0.5, so the interval is [0.5, 0.5]; the mean difference is −0.5 × its mean."""
    base = write_run(tmp_path / "lake-a", {"below:1": 0.5, "max": 0.5})
    out = goals(tmp_path / "lake-a").stdout
    level = target_line(out, "below:1")
    assert "| misclassified_share | 40 |" in level
    assert "| 0.500 [0.500, 0.500] | meets |" in level
    extreme = target_line(out, "max")
    assert "| location_error_m |" in extreme and "| 0.500 [0.500, 0.500] | meets |" in extreme
    row = next(x for x in out.splitlines() if "| correlation | brier | 100 |" in x)
    assert f"{-0.5 * base[:, 100].mean():+.4g} [" in row
    cost = out.split("What a goal costs the map")[1]
    assert "| 1.200 [1.200, 1.200] |" in cost


def test_the_verdict_flips_at_0_7(tmp_path):
    """0.69 of the map planner's misclassified share meets the target, 0.71 misses it; a
    ratio of min is reported but not judged a target."""
    write_run(tmp_path / "lake-a", {"below:1": 0.69, "max": 0.71, "min": 0.5})
    out = goals(tmp_path / "lake-a").stdout
    assert target_line(out, "below:1").endswith("| 0.690 [0.690, 0.690] | meets |")
    assert target_line(out, "max").endswith("| 0.710 [0.710, 0.710] | misses |")
    assert target_line(out, "min").endswith("| (meets; not a target) |")


def test_a_noisy_ratio_has_an_interval_around_it(tmp_path):
    """Trials with noise around 0.5: the 95 % interval of the ratio of means holds it."""
    run = tmp_path / "lake-a"
    write_run(run, {"below:1": 0.5})
    goal_csv = run / "goal-below-1_plan_for-goal" / "goal.csv"
    df = pd.read_csv(goal_csv)
    noise = np.random.default_rng(2).uniform(0.8, 1.2, size=len(df))
    df["misclassified_share"] *= noise
    df.to_csv(goal_csv, index=False)
    cell = target_line(goals(run).stdout, "below:1").split(" | ")[7]
    lo, hi = map(float, cell.split("[")[1].rstrip("]").split(", "))
    assert lo < 0.5 < hi and hi - lo < 0.2


def test_reliability_names_the_decile_off_by_more_than_005(tmp_path):
    """Decile 0.3–0.4 observed 0.06 above its mean p fails; 0.7–0.8 at 0.04 does not; a
    sparse decile (50 cells) 0.2 off fails over all deciles but not over the dense ones."""
    rel = calibrated()
    rel["observed"] = (CENTRES + [0, 0, 0, 0.06, 0, 0, 0, 0.04, 0, 0]).tolist()
    sparse = calibrated()
    sparse["cells"][9] = 50
    sparse["observed"][9] = CENTRES[9] - 0.2
    write_run(tmp_path / "lake-a", {"below:1": 0.5}, rel=rel)
    write_run(tmp_path / "lake-b", {"above:1": 0.5}, rel=sparse)
    out = goals(tmp_path / "lake-a", tmp_path / "lake-b").stdout
    rows = [x for x in out.split("## Reliability of p")[1].splitlines() if "| 75 |" in x]
    off = next(x for x in rows if x.startswith("| lake-a | below:1 | goal |"))
    assert "| 0.060 | fails: 0.3–0.4 (+0.060) | 0.060 | fails: 0.3–0.4 (+0.060) |" in off
    assert "0.7–0.8 (+0.040)" not in off
    few = next(x for x in rows if x.startswith("| lake-b | above:1 | map |"))
    assert "| 0.200 | fails: 0.9–1.0 (-0.200) | 0.000 | holds | 0.9–1.0 (50) |" in few


def only_map(run: Path) -> None:
    doc = json.loads((run / "summary.json").read_text())
    for s in doc["settings"]:
        s["summary"]["config"]["mission"]["goal"] = "map"
    (run / "summary.json").write_text(json.dumps(doc))


def drop_map_partner(run: Path) -> None:
    doc = json.loads((run / "summary.json").read_text())
    doc["settings"] = [s for s in doc["settings"] if not s["name"].endswith("map")]
    (run / "summary.json").write_text(json.dumps(doc))


def drop_a_trial(run: Path) -> None:
    path = run / "goal-below-1_plan_for-map" / "goal.csv"
    df = pd.read_csv(path)
    df[df.trial != 3].to_csv(path, index=False)


@pytest.mark.parametrize(
    ("spoil", "says"),
    [
        (lambda run: shutil.rmtree(run), "no such file"),
        (only_map, "no goal settings"),
        (drop_map_partner, "has no setting with plan_for = map"),
        (lambda run: (run / "goal-below-1_plan_for-goal" / "goal.csv").unlink(), "goal.csv"),
        (drop_a_trial, "unpaired trials under correlation (in only one: 3)"),
    ],
    ids=["not-a-run", "no-goal-settings", "unpaired-setting", "no-goal-csv", "unpaired-trials"],
)
def test_bad_input_is_one_error_line(tmp_path, spoil, says):
    """A folder that is not a goals sweep, or one the comparison cannot pair: exit 2."""
    run = tmp_path / "lake-a"
    write_run(run, {"below:1": 0.5}, trials=5)
    spoil(run)
    got = goals(run, check=False)
    assert got.returncode == 2
    assert got.stderr.startswith("error: ") and got.stderr.strip().count("\n") == 0
    assert says in got.stderr and "Traceback" not in got.stderr


def test_a_step_the_sweep_lacks_is_an_error(tmp_path):
    """--steps past the horizon: one error line naming the steps there are."""
    write_run(tmp_path / "lake-a", {"below:1": 0.5}, trials=5)
    got = goals(tmp_path / "lake-a", "--steps", "25,150", check=False)
    assert got.returncode == 2 and "no step 150 (steps 0–100)" in got.stderr

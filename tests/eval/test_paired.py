"""Equivalence, not identity (issue 25): the paired bootstrap test of two runs, and the
small setting CI runs so that a change of behaviour is caught, not only one of speed.

``tests/eval/equivalence-reference.csv`` holds the exact path's MSE at steps 25, 75 and
150 of 24 trials on Lac Hertel (the paper's setting), for the paper planner and the
default, with and without h_s (written with issue 25's tie rule: ``python
tests/eval/test_paired.py --write``, only for a change meant to change results). The
check runs the same trials with the code as it is and asks :mod:`aslap.eval.paired` for
its verdict, with the bound widened from ±5 % at 200 trials to ±60 % at 24. The width of
the interval goes as 1/√n (×2.9), and with few trials one mission's fate moves the mean
(a paper-planner mission that escapes its stall, or not): measured with the tie-rule
change itself standing in for a change of rounding (old rule against new, these 24
trials), the widest interval end was 47 %, at the paper planner's step 150. A planner
that decides otherwise fails it (checked: the paper planner's missions judged against the
default's reference differ by +160 % and more at steps 75 and 150).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from aslap.config import MissionConfig, ScenarioConfig
from aslap.errors import InputError
from aslap.eval.paired import bootstrap_interval, paired_rows, verdict
from aslap.sim.experiment import run_trials
from aslap.sim.streams import trial_starts
from aslap.world.scenario import build_world

REFERENCE = Path(__file__).with_name("equivalence-reference.csv")
TRIALS = 24
STEPS = (25, 75, 150)
MARGIN = 0.60
PLANNERS = ("paper", "lookahead")


def frame(mse: np.ndarray, name="base", condition="correlation") -> pd.DataFrame:
    """A results frame of trials × steps (steps 0..)."""
    T, S = mse.shape
    return pd.DataFrame(
        {
            "name": name,
            "condition": condition,
            "trial": np.repeat(np.arange(T), S),
            "step": np.tile(np.arange(S), T),
            "mse": mse.reshape(-1),
        }
    )


def test_the_interval_is_the_mean_plus_minus_its_normal_quantiles():
    """For many normal differences the percentile bootstrap of the mean is close to the
    closed form μ̂ ± 1.645 σ̂ / √n."""
    d = np.random.default_rng(0).normal(0.3, 2.0, size=2000)
    lo, hi = bootstrap_interval(d, np.random.default_rng(1))
    half = 1.6449 * d.std(ddof=1) / np.sqrt(len(d))
    np.testing.assert_allclose([lo, hi], [d.mean() - half, d.mean() + half], atol=0.1 * half)
    assert bootstrap_interval(np.zeros(5), np.random.default_rng(1)) == (0.0, 0.0)


def test_the_verdicts_equivalent_different_and_inconclusive():
    rng = np.random.default_rng(2)
    exact = rng.uniform(0.9, 1.1, size=(200, 30))
    rounding = exact * (1 + 1e-12 * rng.standard_normal(exact.shape))
    rows = paired_rows(frame(exact), frame(rounding), steps=(25,))
    assert verdict(rows) == "equivalent" and rows[0].changed == 200
    assert verdict(paired_rows(frame(exact), frame(exact * 1.10), steps=(25,))) == "different"
    noisy = exact + rng.normal(0.0, 0.5, size=exact.shape)  # wide interval across ±5 %
    assert verdict(paired_rows(frame(exact), frame(noisy), steps=(25,))) == "inconclusive"
    small = exact * (1 + 0.03)  # 3 % worse everywhere: inside ±5 %, yet not inside ±2 %
    assert verdict(paired_rows(frame(exact), frame(small), steps=(25,))) == "equivalent"
    assert verdict(paired_rows(frame(exact), frame(small), (25,), margin=0.02)) == "different"


def test_runs_that_do_not_pair_are_refused():
    a = frame(np.ones((5, 30)))
    with pytest.raises(InputError, match="other trials"):
        paired_rows(a, frame(np.ones((6, 30))))
    with pytest.raises(InputError, match="other settings or conditions"):
        paired_rows(a, frame(np.ones((5, 30)), condition="independent"))
    with pytest.raises(InputError, match="no step 75"):
        paired_rows(a, a)
    with pytest.raises(InputError, match="margin"):
        paired_rows(a, a, steps=(25,), margin=5.0)


def small_setting(survey: str, planners=PLANNERS) -> pd.DataFrame:
    """The small setting on the survey at ``survey``, run by the code as it is: a results
    frame of its checked steps."""
    world = build_world(ScenarioConfig(data=survey))
    starts = trial_starts(world.grid.n_cells, world.n_sensors, TRIALS, 0)
    rows = []
    for planner in planners:
        cfg = MissionConfig(planner=planner)
        trials = list(range(TRIALS))
        for cond, k, doc in run_trials(
            world, cfg, ("correlation", "independent"), trials, starts, 0
        ):
            for t in STEPS:
                rows.append((planner, cond, k, t, doc["mse"][t]))
    return pd.DataFrame(rows, columns=["name", "condition", "trial", "step", "mse"])


@pytest.fixture(scope="module")
def now(lac_hertel_csv) -> pd.DataFrame:
    return small_setting(str(lac_hertel_csv))


@pytest.fixture(scope="module")
def reference() -> pd.DataFrame:
    return pd.read_csv(REFERENCE)


def test_the_code_is_equivalent_to_the_exact_path_on_a_small_setting(now, reference):
    rows = paired_rows(reference, now, STEPS, MARGIN)
    assert len(rows) == len(PLANNERS) * 2 * len(STEPS)
    bad = [r for r in rows if r.verdict != "equivalent"]
    assert not bad, bad


def test_the_small_setting_catches_a_change_of_behaviour(now, reference):
    """The paper planner's missions judged against the default planner's reference."""
    swapped = now[now["name"] == "paper"].assign(name="lookahead")
    rows = paired_rows(reference[reference["name"] == "lookahead"], swapped, STEPS, MARGIN)
    assert verdict(rows) == "different"


if __name__ == "__main__" and "--write" in sys.argv:
    csv = os.environ.get(
        "ASLAP_LAC_HERTEL_CSV",
        str(REFERENCE.parents[3] / "shared/data/lac-hertel/water_quality_measurments.csv"),
    )
    small_setting(csv).to_csv(REFERENCE, index=False, float_format="%.17g")


def test_the_script_prints_its_verdict_and_refuses_bad_input_in_one_line(tmp_path):
    """scripts/paired.py: exit 0 and the verdict for two runs of one setting, exit 2 and
    one error line for a folder that is not a run."""
    import subprocess

    script = Path(__file__).resolve().parents[2] / "scripts" / "paired.py"
    rng = np.random.default_rng(3)
    for name in ("exact", "new"):
        (tmp_path / name).mkdir()
    mse = rng.uniform(0.5, 1.0, size=(30, 151))
    frame(mse).to_parquet(tmp_path / "exact" / "results.parquet")
    frame(mse * (1 + 1e-13)).to_parquet(tmp_path / "new" / "results.parquet")
    ok = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "exact"), str(tmp_path / "new")],
        capture_output=True,
        text=True,
    )
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.strip().endswith("verdict: equivalent")
    bad = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "exact"), str(tmp_path / "nothing")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        f"error: {tmp_path / 'nothing'}: no results.parquet (not an aslap experiment folder)"
    ]

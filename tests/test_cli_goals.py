"""--goal and --plan-for on the simulation commands: bad goals are one error line, exit
2 and nothing written; a goal's metrics reach goal.csv and summary.json."""

from __future__ import annotations

import csv
import json

import pytest

from aslap.cli import main

FAST = ["--grid", "12x14", "--horizon", "6"]


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("command", ["simulate", "experiment"])
@pytest.mark.parametrize(
    "goal,needle",
    [
        ("below:", "needs a value"),
        ("below", "needs a value"),
        ("above:ten", "finite number"),
        ("deepest", "unknown goal"),
        ("below:99", "the whole lake"),  # above the synthetic latent's range
        ("above:99", "empty"),
        ("below:-99", "empty"),
    ],
)
def test_a_bad_goal_is_one_error_line_exit_2_and_nothing_written(
    tmp_path, capsys, command, goal, needle
):
    out = tmp_path / "out"
    extra = ["--trials", "2"] if command == "experiment" else []
    code, _, err = run([command, *FAST, *extra, "--goal", goal, "--out", out], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], err
    assert not out.exists()


def test_an_experiment_with_a_goal_writes_goal_csv_and_its_summary(tmp_path, capsys):
    out = tmp_path / "e"
    code, stdout, err = run(
        ["experiment", *FAST, "--trials", "3", "--goal", "below:0.3437", "--out", out], capsys
    )
    assert code == 0, err
    with open(out / "goal.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == [
        "condition",
        "trial",
        "step",
        "misclassified_share",
        "uncertain_share",
        "brier",
    ]
    assert len(rows) == 2 * 3 * 7  # conditions × trials × steps 0..6
    for r in rows:
        for k in ("misclassified_share", "uncertain_share", "brier"):
            assert 0.0 <= float(r[k]) <= 1.0
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    goal = summary["correlation"]["goal"]
    assert len(goal["brier"]["median"]) == 7
    assert summary["config"]["mission"]["goal"] == "below:0.3437"
    assert "below:0.3437: median misclassified_share" in stdout


def test_a_map_experiment_writes_no_goal_csv(tmp_path, capsys):
    out = tmp_path / "e"
    code, _, err = run(["experiment", *FAST, "--trials", "2", "--out", out], capsys)
    assert code == 0, err
    assert not (out / "goal.csv").exists()
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert "goal" not in summary["correlation"]


def test_the_map_goal_keeps_the_settings_keys():
    """Settings of before (goal map, plan for the goal) keep their keys and so their
    finished units; a goal makes a new key."""
    from aslap.config import ExperimentConfig, MissionConfig
    from aslap.sweep.spec import setting_key

    base = ExperimentConfig()
    assert setting_key(base) == setting_key(
        ExperimentConfig(mission=MissionConfig(goal="map", plan_for="goal"))
    )
    assert setting_key(base) != setting_key(ExperimentConfig(mission=MissionConfig(goal="max")))

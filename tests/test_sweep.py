import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import distributed  # the test extra installs it: missing is a failure, not a skip
import numpy as np
import pandas as pd
import pytest

from aslap.cli import main
from aslap.config import ExperimentConfig, MissionConfig, ScenarioConfig
from aslap.errors import InputError
from aslap.sweep import load_sweep, make_setting, run_sweep

SWEEP = """
[scenario]
data = "synthetic"

[mission]
horizon = {horizon}
planner = "paper"

[experiment]
trials = {trials}

[sweep]
"mission.objective" = ["total", "epistemic"]
"""


def sweep_file(tmp_path, horizon=6, trials=4, text=SWEEP):
    path = tmp_path / "sweep.toml"
    path.write_text(text.format(horizon=horizon, trials=trials))
    return path


def tidy(folder: Path) -> pd.DataFrame:
    return pd.read_parquet(folder / "results.parquet")


def test_sweep_file_resolves_the_product_of_its_lists(tmp_path):
    path = sweep_file(tmp_path, text=SWEEP + '"mission.robots_per_sensor" = [1, 2]\n')
    settings = load_sweep(path)
    assert [s.name for s in settings] == [
        "objective-total_robots_per_sensor-1",
        "objective-total_robots_per_sensor-2",
        "objective-epistemic_robots_per_sensor-1",
        "objective-epistemic_robots_per_sensor-2",
    ]
    assert settings[3].config.mission.robots_per_sensor == 2
    assert settings[3].config.mission.objective == "epistemic"
    assert settings[0].config.mission.horizon == 6 and settings[0].config.trials == 4
    assert len({s.key for s in settings}) == 4


def test_key_ignores_trials_and_workers_but_not_the_setting():
    base = ExperimentConfig(scenario=ScenarioConfig(), mission=MissionConfig(horizon=5), trials=3)
    more = ExperimentConfig(
        scenario=ScenarioConfig(), mission=MissionConfig(horizon=5), trials=9, workers=2
    )
    other = ExperimentConfig(scenario=ScenarioConfig(), mission=MissionConfig(horizon=6), trials=3)
    assert make_setting(base).key == make_setting(more).key != make_setting(other).key


@pytest.mark.parametrize(
    "text, message",
    [
        ("[mission]\nhorizn = 5\n", "unknown key 'horizn' in [mission]; valid: horizon"),
        ("[planner]\nx = 1\n", "unknown section [planner]"),
        ('[sweep]\n"mission.objective" = "total"\n', "needs a non-empty list"),
        ('[sweep]\n"mission.speed" = [1]\n', "unknown sweep key 'mission.speed'"),
        ("[mission]\nhorizon = 0\n", "--horizon"),
        ("[mission\n", "not valid TOML"),
    ],
)
def test_bad_sweep_files_are_refused_with_one_line(tmp_path, capsys, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=None) as err:
        load_sweep(path)
    assert message in str(err.value)
    assert "\n" not in str(err.value)
    code = main(["experiment", "--config", str(path), "--out", str(tmp_path / "o")])
    assert code == 2 and not (tmp_path / "o").exists()
    assert capsys.readouterr().err.startswith("error:")


def test_config_and_setting_options_together_are_refused(tmp_path, capsys):
    path = sweep_file(tmp_path)
    code = main(
        ["experiment", "--config", str(path), "--horizon", "9", "--out", str(tmp_path / "o")]
    )
    assert code == 2 and "--horizon" in capsys.readouterr().err


def test_rerun_skips_finished_units_and_recomputes_damaged_ones(tmp_path, capsys):
    path = sweep_file(tmp_path)
    full, part = tmp_path / "full", tmp_path / "part"
    assert main(["experiment", "--config", str(path), "--out", str(full), "--workers", "1"]) == 0
    assert main(["experiment", "--config", str(path), "--out", str(part), "--workers", "2"]) == 0
    units = sorted((part / "units").rglob("trial-*.json"))
    assert len(units) == 8  # 2 settings × 4 trials
    units[0].unlink()
    units[1].write_text(units[1].read_text().replace('"mse"', '"msx"', 1))  # damaged
    doc = json.loads(units[2].read_text())
    doc["result"]["correlation"]["mse"][0] += 1.0  # tampered: checksum no longer matches
    units[2].write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["experiment", "--config", str(path), "--out", str(part), "--workers", "1"]) == 0
    assert "3 unit(s) computed, 5 already done" in capsys.readouterr().out
    pd.testing.assert_frame_equal(tidy(part), tidy(full))
    for name in ("objective-total", "objective-epistemic"):
        assert (part / name / "mse.csv").read_bytes() == (full / name / "mse.csv").read_bytes()
    manifest = json.loads((part / "manifest.json").read_text())
    assert [s["name"] for s in manifest["settings"]] == ["objective-total", "objective-epistemic"]
    assert manifest["aslap_version"] and "seed" in manifest["settings"][0]


def test_tidy_results_carry_the_swept_parameters(tmp_path):
    path = sweep_file(tmp_path)
    out = tmp_path / "o"
    assert main(["experiment", "--config", str(path), "--out", str(out)]) == 0
    df = tidy(out)
    assert set(df.columns) >= {
        "setting",
        "name",
        "mission.objective",
        "condition",
        "trial",
        "step",
        "mse",
    }
    assert len(df) == 2 * 2 * 4 * 7  # settings × conditions × trials × steps
    assert set(df["mission.objective"]) == {"total", "epistemic"}
    summary = json.loads((out / "summary.json").read_text())
    assert [s["name"] for s in summary["settings"]] == ["objective-total", "objective-epistemic"]
    # One setting's folder is the experiment contract of the previous issues.
    one = pd.read_csv(out / "objective-total" / "mse.csv")
    assert list(one.columns) == ["condition", "trial", "step", "mse"]


def test_changing_a_setting_never_mixes_with_old_results(tmp_path):
    out = tmp_path / "o"
    assert (
        main(["experiment", "--config", str(sweep_file(tmp_path, horizon=6)), "--out", str(out)])
        == 0
    )
    assert (
        main(["experiment", "--config", str(sweep_file(tmp_path, horizon=7)), "--out", str(out)])
        == 0
    )
    df = tidy(out)
    assert df.step.max() == 7 and df.setting.nunique() == 2  # only the new settings
    assert len(list((out / "units").iterdir())) == 4  # old units kept, not reused


def test_a_failing_unit_is_recorded_and_the_sweep_goes_on(tmp_path, monkeypatch, capsys):
    import aslap.sweep.backends as backends

    real = backends.run_trials

    def flaky(world, mission, conditions, trials, starts, seed):
        if 2 in trials:
            raise FloatingPointError("injected failure in trial 2")
        return real(world, mission, conditions, trials, starts, seed)

    monkeypatch.setattr(backends, "run_trials", flaky)
    out = tmp_path / "o"
    code = main(
        ["experiment", "--horizon", "5", "--trials", "4", "--workers", "1", "--out", str(out)]
    )
    assert code == 1
    assert "1 unit(s) failed" in capsys.readouterr().err
    failures = json.loads((out / "failures.json").read_text())
    assert [f["trial"] for f in failures] == [2]
    assert "injected failure" in failures[0]["error"]
    assert sorted(pd.read_csv(out / "mse.csv").trial.unique()) == [0, 1, 3]


def test_sigkill_part_way_then_rerun_gives_the_uninterrupted_results(tmp_path):
    path = sweep_file(tmp_path, horizon=40, trials=60)
    cmd = [sys.executable, "-m", "aslap", "experiment", "--config", str(path), "--workers", "1"]
    full = tmp_path / "full"
    subprocess.run([*cmd, "--out", str(full)], check=True, capture_output=True)
    killed = tmp_path / "killed"
    proc = subprocess.Popen([*cmd, "--out", str(killed)], stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if len(list((killed / "units").rglob("trial-*.json"))) >= 25:
            break
        time.sleep(0.005)
    assert proc.poll() is None, "the sweep finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    written = len(list((killed / "units").rglob("trial-*.json")))
    assert 25 <= written < 120 and not (killed / "results.parquet").exists()
    subprocess.run([*cmd, "--out", str(killed)], check=True, capture_output=True)
    pd.testing.assert_frame_equal(tidy(killed), tidy(full))
    assert not list(killed.rglob(".*.json"))  # no temporary file left behind


def test_dask_local_cluster_gives_the_local_results(tmp_path):

    settings = load_sweep(sweep_file(tmp_path, horizon=6, trials=3))
    local = run_sweep(settings, tmp_path / "local", workers=1)
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        remote = run_sweep(settings, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert remote.computed == local.computed == 6 and not remote.failures
    pd.testing.assert_frame_equal(remote.mse, local.mse)
    np.testing.assert_array_equal(remote.mse.mse.to_numpy(), local.mse.mse.to_numpy())


def test_a_sweep_with_a_bad_setting_writes_nothing(tmp_path, capsys):
    good = tmp_path / "good"
    path = sweep_file(tmp_path)
    assert main(["experiment", "--config", str(path), "--out", str(good)]) == 0
    from tests.test_cli import snapshot

    before = snapshot(good)
    bad = tmp_path / "bad.toml"
    bad.write_text(
        SWEEP.format(horizon=6, trials=4) + '"scenario.observables" = [["z1"], ["z9"]]\n'
    )
    assert main(["experiment", "--config", str(bad), "--out", str(good)]) == 2
    assert "z9" in capsys.readouterr().err
    assert snapshot(good) == before


def test_settings_without_a_budget_keep_the_keys_they_had():
    """Keys of the code before budgets existed (computed there): their finished units
    are found again."""
    lh = ExperimentConfig(
        scenario=ScenarioConfig(data="lac-hertel"), mission=MissionConfig(planner="paper")
    )
    assert make_setting(ExperimentConfig()).key == (
        "ba927e530a4e9b5ccdc0df9d3a194c5392a6f29d10ede7c4bf5c9bfbd46c9952"
    )
    assert make_setting(lh).key == (
        "1f67b0ae6c057c006845d1c0af653ad9001df4bc0ceccf26c4160ef62b8df0a3"
    )
    with_budget = ExperimentConfig(mission=MissionConfig(budget=500.0))
    assert make_setting(with_budget).key != make_setting(ExperimentConfig()).key


BUDGET_SWEEP = """
[scenario]
data = "synthetic"
grid = "14x16"
seed = 3

[mission]
horizon = 30
planner = "paper"
budget_per_robot = {{1 = 250}}
recover = "start"

[experiment]
trials = {trials}

[sweep]
"mission.budget" = [300, 600]
"""


def test_a_sweep_over_budgets_ends_every_mission_home(tmp_path, capsys):
    path = sweep_file(tmp_path, trials=3, text=BUDGET_SWEEP)
    settings = load_sweep(path)
    assert [s.config.mission.budget for s in settings] == [300.0, 600.0]
    assert settings[0].config.mission.budget_per_robot == ((1, 250.0),)
    out = tmp_path / "run"
    assert main(["experiment", "--config", str(path), "--out", str(out)]) == 0
    for s in settings:
        summary = json.loads((out / s.name / "summary.json").read_text())
        for cond in ("correlation", "independent"):
            b = summary[cond]["budget"]
            assert b["ended_home_share"] == 1.0 == b["missions_ended_home_share"]
            limits = [s.config.mission.budget, 250.0]
            pairs = zip(b["robot_distance_median"], limits, strict=True)
            assert all(d <= m * (1 + 1e-9) for d, m in pairs)
            curve = b["mse_by_distance"]
            assert curve["distance_m"][0] == 0.0 and curve["missions"][0] == 3
            cov = b["coverage95_by_distance"]
            assert cov["distance_m"] == curve["distance_m"]
            assert all(0.0 <= c <= 1.0 for c in cov["median"])
        mse = pd.read_csv(out / s.name / "mse.csv")
        assert list(mse.columns) == ["condition", "trial", "step", "mse", "distance_m"]
        assert (mse.groupby(["condition", "trial"])["distance_m"].diff().dropna() >= 0).all()

"""The mission-day world (``--mission-day SHIFT``): the models are learned on the survey,
the truth is the lake on the day, a drifted variant of the survey's fields."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from aslap.cli import main
from aslap.config import ExperimentConfig, ScenarioConfig
from aslap.data.synthetic import (
    COLUMNS,
    day_correlation,
    mission_day_fields,
    synthetic_survey,
)
from aslap.errors import InputError
from aslap.sweep import load_sweep, make_setting
from aslap.world.scenario import build_world

SEEDS = (0, 1, 2)
SHIFT = 1.0
GRID = (12, 14)  # small worlds (about 125 cells), as the command-line tests use
# At the cells, against the survey's gridded truth (a GP fit, not the fields the day is
# built from) and over the grid rather than the track the day is matched on, the
# correlation and the level come out near, not at, their targets: measured on these
# seeds within 0.03 of ρ and within 3 % of SHIFT·sd; the tolerances leave room for that.
CORR_TOL = 0.05
LEVEL_TOL = 0.06


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def worlds():
    """Per seed: the survey's world and the mission day's (SHIFT = 1), default columns."""
    return {
        seed: (
            build_world(ScenarioConfig(seed=seed, grid=GRID)),
            build_world(ScenarioConfig(seed=seed, grid=GRID, mission_day=SHIFT)),
        )
        for seed in SEEDS
    }


def test_day_correlation_is_one_over_one_plus_shift():
    """ρ(SHIFT) = 1 / (1 + SHIFT): 1 with no shift, ½ at 1, ⅙ at the largest (5)."""
    assert day_correlation(0.0) == 1.0
    assert abs(day_correlation(1.0) - 0.5) < 1e-15
    assert abs(day_correlation(5.0) - 1 / 6) < 1e-15


def test_no_shift_gives_the_fields_the_survey_was_logged_from():
    """SHIFT = 0 is the survey's noise-free fields: the logged values less them are the
    sensor noise alone (sd 0.02; for φ also ε, sd √(0.05² + 0.02²) = 0.0539)."""
    sv = synthetic_survey(4, ("z1", "z2", "z3", "z4"), "phi")
    clean = mission_day_fields(4, 0.0, sv.xy)
    for k in COLUMNS:
        noise = sv.column(k) - clean[k]
        expected = np.hypot(0.05, 0.02) if k == "phi" else 0.02
        assert abs(noise.std() / expected - 1) < 0.05, k
        assert abs(noise.mean()) < 0.002, k  # about 6 standard errors (n ≈ 3500)


@pytest.mark.parametrize("shift", [0.5, 1.0, 3.0])
def test_on_the_track_the_day_correlates_at_rho_and_is_raised_by_shift_sds(shift):
    """Along the survey's track, each of z1..z4 on the day has correlation ρ with the
    survey's field, the same spread, and a mean SHIFT survey sds higher (by
    construction, to rounding)."""
    xy = synthetic_survey(7).xy
    survey, day = mission_day_fields(7, 0.0, xy), mission_day_fields(7, shift, xy)
    rho = day_correlation(shift)
    for k in ("z1", "z2", "z3", "z4"):
        sd = survey[k].std()
        assert abs(np.corrcoef(survey[k], day[k])[0, 1] - rho) < 1e-9, k
        assert abs(day[k].std() / sd - 1) < 1e-9, k
        assert abs((day[k].mean() - survey[k].mean()) / (shift * sd) - 1) < 1e-9, k


def _phi_less_observed_part(f: dict, lift: dict) -> np.ndarray:
    """φ less the module docstring's formula of z1..z3 (taken ``lift`` lower): what is
    left is 0.15 u5 plus, on the mission day, the smooth change SHIFT · A · w."""
    z = {k: f[k] - lift.get(k, 0.0) for k in ("z1", "z2", "z3")}
    return f["phi"] - (
        np.tanh(1.2 * z["z1"]) - 0.5 * z["z2"] + 0.3 * z["z1"] * z["z2"] + 0.2 * z["z3"]
    )


@pytest.mark.parametrize("seed", [0, 7, 11])
def test_phi_does_not_follow_the_rise_and_changes_by_a_half_spread_per_shift(seed):
    """On the track: φ' is the formula of the day's (unraised) drivers plus SHIFT · A · w,
    w of mean 0 and sd 1 and A = ½ sd(φ). So φ' less the formula of the day's z's (less
    their rise) keeps the survey's mean exactly, and at SHIFT = 3 its spread is
    √(0.15² var(u5) + (1.5 sd φ)²), up to the small empirical correlation of u5' and w
    (measured within 4 % on these seeds)."""
    xy = synthetic_survey(seed).xy
    survey, day = mission_day_fields(seed, 0.0, xy), mission_day_fields(seed, 3.0, xy)
    lift = {k: 3.0 * survey[k].std() for k in ("z1", "z2", "z3")}
    r0, r = _phi_less_observed_part(survey, {}), _phi_less_observed_part(day, lift)
    assert abs(r.mean() - r0.mean()) < 1e-12
    expected = np.sqrt(r0.var() + (3.0 * 0.5 * survey["phi"].std()) ** 2)
    assert abs(r.std() / expected - 1) < 0.06


def test_zero_shift_world_is_todays_world_bit_for_bit(worlds):
    """--mission-day 0 is off: the same truth bits and the same settings key."""
    cfg = ScenarioConfig(seed=0, grid=GRID)
    a, b = worlds[0][0], build_world(dataclasses.replace(cfg, mission_day=0.0))
    assert np.array_equal(a.truth, b.truth) and np.array_equal(a.latent_truth, b.latent_truth)
    base = make_setting(ExperimentConfig(scenario=cfg)).key
    zero = make_setting(ExperimentConfig(scenario=dataclasses.replace(cfg, mission_day=0.0)))
    day = make_setting(ExperimentConfig(scenario=dataclasses.replace(cfg, mission_day=1)))
    assert zero.key == base != day.key


def test_day_observables_correlate_with_the_survey_truth_at_about_rho(worlds):
    for seed, (survey, day) in worlds.items():
        for s in range(survey.n_sensors):
            corr = np.corrcoef(survey.truth[:, s], day.truth[:, s])[0, 1]
            assert abs(corr - day_correlation(SHIFT)) < CORR_TOL, (seed, s, corr)


def test_day_observables_are_raised_by_shift_survey_sds(worlds):
    for seed, (survey, day) in worlds.items():
        for s in range(survey.n_sensors):
            rise = day.truth[:, s].mean() - survey.truth[:, s].mean()
            ratio = rise / (SHIFT * survey.truth[:, s].std())
            assert abs(ratio - 1) < LEVEL_TOL, (seed, s, ratio)
        # Normalised with the survey's scalers, the raised fields leave [0, 1].
        assert day.truth.max() > 1.0


def test_g_fits_the_survey_better_than_the_day(worlds):
    """The relationship changed: g on the day's true observables misses the day's
    latent by far more than it misses the survey's (the oracle floor, here > 20×)."""
    for seed, (survey, day) in worlds.items():
        assert day.oracle_floor() > 20 * survey.oracle_floor(), seed


def test_the_floor_grows_with_the_shift(worlds):
    survey, day = worlds[0]
    floors = [
        survey.oracle_floor(),
        build_world(ScenarioConfig(seed=0, grid=GRID, mission_day=0.5)).oracle_floor(),
        day.oracle_floor(),
        build_world(ScenarioConfig(seed=0, grid=GRID, mission_day=3.0)).oracle_floor(),
    ]
    assert all(a < b for a, b in zip(floors, floors[1:], strict=False)), floors


def test_the_models_are_the_survey_models(worlds):
    """Only the truth changes: g's training data, the kernels and h_s are the survey's."""
    for survey, day in worlds.values():
        g, g_day = survey.latent_map, day.latent_map
        assert np.array_equal(g.X_, g_day.X_) and np.array_equal(g.y_, g_day.y_)
        assert survey.spatial == day.spatial and survey.scalers == day.scalers
        for h, h_day in zip(survey.correlations, day.correlations, strict=True):
            assert np.array_equal(h.sum_, h_day.sum_) and np.array_equal(h.weights_, h_day.weights_)
        assert survey.residuals == day.residuals
        assert not np.allclose(survey.truth, day.truth)


def test_same_seed_same_day_other_seed_other_day(worlds):
    again = build_world(ScenarioConfig(seed=0, grid=GRID, mission_day=SHIFT))
    day0, day1 = worlds[0][1], worlds[1][1]
    assert np.array_equal(again.truth, day0.truth)
    assert np.array_equal(again.latent_truth, day0.latent_truth)
    xy = synthetic_survey(0).xy[:50]
    other = mission_day_fields(1, SHIFT, xy)["z1"]
    assert np.abs(mission_day_fields(0, SHIFT, xy)["z1"] - other).max() > 0.1
    assert not np.array_equal(day0.truth.shape, day1.truth.shape) or (
        np.abs(day0.truth - day1.truth).max() > 0.1
    )


@pytest.mark.parametrize("bad", [-0.5, float("nan"), float("inf"), 6, 5.01, "1", True])
def test_bad_shifts_are_refused_naming_the_option(bad):
    with pytest.raises(InputError, match="--mission-day must be a number from 0"):
        ScenarioConfig(mission_day=bad)


def test_the_largest_shift_is_taken_and_an_int_becomes_a_float():
    assert ScenarioConfig(mission_day=5).mission_day == 5.0
    assert isinstance(ScenarioConfig(mission_day=1).mission_day, float)


@pytest.mark.parametrize("text", ["-1", "nan", "6", "abc"])
def test_bad_shift_on_the_command_line_is_one_error_line_and_exit_2(tmp_path, capsys, text):
    code, _, err = run(["simulate", "--mission-day", text, "--out", tmp_path / "o"], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), err
    assert "--mission-day" in lines[0]
    assert not (tmp_path / "o").exists()


def test_real_data_is_refused():
    msg = r"--mission-day needs the synthetic scenario \(on real data use --fit-split\)"
    with pytest.raises(InputError, match=msg):
        ScenarioConfig(data="lac-hertel", mission_day=1.0)
    # A survey handed in that is not the synthetic one.
    logged = dataclasses.replace(synthetic_survey(3), source="lake.csv")
    with pytest.raises(InputError, match=msg):
        build_world(ScenarioConfig(seed=3, grid=(14, 16), mission_day=1.0), logged)


def test_real_data_on_the_command_line(tmp_path, capsys):
    csv = tmp_path / "lake.csv"
    csv.write_text("latitude,longitude,temp_c,ph\n45.5,-73.2,20,7\n")
    code, _, err = run(
        ["simulate", "--data", csv, "--mission-day", "1", "--out", tmp_path / "o"], capsys
    )
    assert code == 2
    assert err.strip() == (
        "error: --mission-day needs the synthetic scenario (on real data use --fit-split)"
    )


def test_simulate_scores_against_the_day(worlds, tmp_path, capsys):
    """End to end: the option reaches the world; the run records it and the day's floor."""
    argv = ["simulate", "--grid", "12x14", "--horizon", "4", "--mission-day", "1"]
    code, _, err = run([*argv, "--out", tmp_path / "m"], capsys)
    assert code == 0, err
    doc = json.loads((tmp_path / "m" / "mission.json").read_text())
    assert doc["config"]["scenario"]["mission_day"] == 1.0
    survey, day = worlds[0]
    assert abs(doc["oracle_floor"] - day.oracle_floor()) < 1e-12
    assert doc["oracle_floor"] > 20 * survey.oracle_floor()


def test_a_sweep_over_the_shift(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(
        '[scenario]\ndata = "synthetic"\n\n[mission]\nhorizon = 4\n\n'
        '[sweep]\n"scenario.mission_day" = [0, 1, 2.5]\n'
    )
    settings = load_sweep(path)
    assert [s.config.scenario.mission_day for s in settings] == [0.0, 1.0, 2.5]
    assert [s.name for s in settings] == ["mission_day-0", "mission_day-1", "mission_day-2.5"]
    plain = ExperimentConfig(scenario=ScenarioConfig(), mission=settings[0].config.mission)
    assert settings[0].key == make_setting(plain).key
    assert len({s.key for s in settings}) == 3
    path.write_text("[scenario]\nmission_day = -1\n")
    with pytest.raises(InputError, match="--mission-day"):
        load_sweep(path)

"""An experiment in memory: ``config.trials`` missions per condition of one setting, run
as a one-setting sweep's units and summarised, without its folder."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import pandas as pd
from tqdm.auto import tqdm

from aslap.config import ExperimentConfig
from aslap.sim.mission import check_team, team_sensors
from aslap.sim.streams import trial_starts
from aslap.sweep.assembly import assemble
from aslap.sweep.backends import BATCH, run_local
from aslap.sweep.spec import make_setting
from aslap.world.scenario import World


@dataclass(frozen=True)
class ExperimentResult:
    """Tidy results and their summary.

    Attributes
    ----------
    mse : pandas.DataFrame
        Columns ``condition, trial, step, mse``; one row per step 0..T of each mission.
    calibration : pandas.DataFrame
        Columns ``condition, trial, step, coverage95, z2`` (the same rows).
    distinct_cells : pandas.DataFrame
        Columns ``condition, trial, distinct_cells`` (cells visited by the whole team).
    summary : dict
        Per condition the arrays ``median``, ``q25``, ``q75`` of the MSE and
        ``coverage95_median`` over steps, plus ``oracle_floor``, ``world``, ``config``
        and ``runtime_s``.
    """

    mse: pd.DataFrame
    calibration: pd.DataFrame
    distinct_cells: pd.DataFrame
    summary: dict[str, Any]


def run_experiment(
    world: World, config: ExperimentConfig, progress: bool = False
) -> ExperimentResult:
    """Run ``config.trials`` missions per condition and summarise them, in memory (the
    units and tables of a one-setting sweep, without its folder)."""
    t0 = time.perf_counter()
    N = len(team_sensors(world.n_sensors, config.mission.robots_per_sensor))
    starts = trial_starts(world.grid.n_cells, N, config.trials, config.scenario.seed)
    check_team(world, config.mission, starts)
    setting = make_setting(config)
    trials = list(range(config.trials))
    pending = [(setting, trials[i : i + BATCH]) for i in range(0, len(trials), BATCH)]
    done: dict[tuple[str, int], dict[str, Any]] = {}
    bar = tqdm(total=config.trials, unit="trial", disable=not progress)

    def record(s, results) -> None:
        for k, res in results:
            if isinstance(res, str):
                raise RuntimeError(f"trial {k}: {res}")
            done[(s.key, k)] = res
        bar.update(len(results))

    with bar:
        run_local(pending, lambda s: world, config.workers, record)
    info = {"oracle_floor": world.oracle_floor(), "world": world.describe()}
    frame, summaries = assemble([setting], done, {setting.key: info})
    keys = ["condition", "trial", "step"]
    distinct = pd.DataFrame(
        [
            {
                "condition": c,
                "trial": k,
                "distinct_cells": done[(setting.key, k)][c]["distinct_cells"],
            }
            for c in config.conditions
            for k in trials
        ]
    )
    summary = {**summaries[setting.key], "runtime_s": time.perf_counter() - t0}
    return ExperimentResult(
        frame[[*keys, "mse"]].copy(),
        frame[[*keys, "coverage95", "z2"]].copy(),
        distinct,
        summary,
    )

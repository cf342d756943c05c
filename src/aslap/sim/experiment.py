"""Experiments: many missions from random starts, under each condition.

Trial k draws its robots' start cells and its sensor-noise stream from the experiment's
seed and k alone, so both conditions of a trial start from the same cells with the
same noise (a paired comparison), and results do not depend on how trials are spread
over worker processes.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import joblib
import numpy as np
import pandas as pd
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits
from tqdm.auto import tqdm

from aslap.config import ExperimentConfig, MissionConfig, to_dict
from aslap.eval.summary import summarise
from aslap.sim.mission import check_supported, run_missions, team_sensors
from aslap.world.scenario import World

IntArray = NDArray[np.int64]

_STARTS_KEY = 0x57A7
_NOISE_KEY = 0x7E57
_PLAN_KEY = 0x91A4


def trial_starts(n_cells: int, n_robots: int, trials: int, seed: int) -> IntArray:
    """Start cells of shape (trials, N), uniform over the water cells."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, _STARTS_KEY]))
    return rng.integers(0, n_cells, size=(trials, n_robots)).astype(np.int64)


def trial_rng(seed: int, trial: int) -> np.random.Generator:
    """The noise stream of one trial (shared by its conditions)."""
    return np.random.default_rng(np.random.SeedSequence([seed, _NOISE_KEY, trial]))


def plan_rng(seed: int, trial: int) -> np.random.Generator:
    """The planner's stream of one trial, apart from its noise stream, so that every
    planner sees the same sensor noise."""
    return np.random.default_rng(np.random.SeedSequence([seed, _PLAN_KEY, trial]))


@dataclass(frozen=True)
class ExperimentResult:
    """Tidy results and their summary.

    Attributes
    ----------
    mse : pandas.DataFrame
        Columns ``condition, trial, step, mse``; one row per step 0..T of each mission.
    distinct_cells : pandas.DataFrame
        Columns ``condition, trial, distinct_cells`` (cells visited by the whole team).
    summary : dict
        Per condition the arrays ``median``, ``q25``, ``q75`` over steps, plus
        ``oracle_floor``, ``config`` and ``runtime_s``.
    """

    mse: pd.DataFrame
    distinct_cells: pd.DataFrame
    summary: dict[str, Any]


def run_trials(
    world: World,
    mission: MissionConfig,
    conditions: tuple[str, ...],
    trials: list[int],
    starts: IntArray,
    seed: int,
) -> list[tuple[str, int, np.ndarray, int]]:
    """Missions of the given trials under every condition, in one lock-step batch per
    condition: (condition, trial, MSE curve, distinct cells visited) per mission."""
    out = []
    # One BLAS thread per worker: the processes are the parallelism. The chunk's trials
    # run as one batch per condition (lock-step missions, each with its own noise
    # stream: the same results as one by one).
    with threadpool_limits(1):
        for cond in conditions:
            cfg = dataclasses.replace(mission, correlation=cond == "correlation")
            rngs = [trial_rng(seed, k) for k in trials]
            plans = [plan_rng(seed, k) for k in trials]
            results = run_missions(world, cfg, starts[trials], rngs, plans)
            for k, res in zip(trials, results, strict=True):
                out.append((cond, k, res.mse, len(np.unique(res.paths))))
    return out


def run_experiment(
    world: World, config: ExperimentConfig, progress: bool = False
) -> ExperimentResult:
    """Run ``config.trials`` missions per condition and summarise them."""
    t0 = time.perf_counter()
    mission = config.mission
    check_supported(world, mission)
    seed = config.scenario.seed
    N = len(team_sensors(world.n_sensors, mission.robots_per_sensor))
    starts = trial_starts(world.grid.n_cells, N, config.trials, seed)
    workers = config.workers or joblib.cpu_count()
    workers = max(1, min(workers, config.trials))
    chunks = [
        c.tolist() for c in np.array_split(np.arange(config.trials), max(workers * 4, 1)) if len(c)
    ]
    jobs = (
        joblib.delayed(run_trials)(world, mission, config.conditions, c, starts, seed)
        for c in chunks
    )
    rows: list[tuple[str, int, np.ndarray, int]] = []
    bar = tqdm(total=config.trials * len(config.conditions), unit="mission", disable=not progress)
    with bar:
        if workers == 1:
            results = (j[0](*j[1], **j[2]) for j in jobs)
        else:
            results = joblib.Parallel(n_jobs=workers, return_as="generator")(jobs)
        for part in results:
            rows.extend(part)
            bar.update(len(part))
    order = {c: i for i, c in enumerate(config.conditions)}
    rows.sort(key=lambda r: (order[r[0]], r[1]))
    T = mission.horizon
    mse = pd.DataFrame(
        {
            "condition": np.repeat([r[0] for r in rows], T + 1),
            "trial": np.repeat([r[1] for r in rows], T + 1).astype(np.int64),
            "step": np.tile(np.arange(T + 1), len(rows)),
            "mse": np.concatenate([r[2] for r in rows]),
        }
    )
    distinct = pd.DataFrame(
        {
            "condition": [r[0] for r in rows],
            "trial": [r[1] for r in rows],
            "distinct_cells": [r[3] for r in rows],
        }
    )
    summary: dict[str, Any] = dict(summarise(mse))
    for cond in config.conditions:
        summary[cond]["distinct_cells_median"] = float(
            distinct.loc[distinct.condition == cond, "distinct_cells"].median()
        )
    summary["oracle_floor"] = world.oracle_floor()
    summary["config"] = to_dict(config)
    summary["runtime_s"] = time.perf_counter() - t0
    return ExperimentResult(mse, distinct, summary)

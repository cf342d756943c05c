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

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits
from tqdm.auto import tqdm

from aslap.config import ExperimentConfig, MissionConfig
from aslap.sim.mission import check_supported, run_missions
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


def run_trials(
    world: World,
    mission: MissionConfig,
    conditions: tuple[str, ...],
    trials: list[int],
    starts: IntArray,
    seed: int,
) -> list[tuple[str, int, dict[str, Any]]]:
    """Missions of the given trials under every condition, in one lock-step batch per
    condition: (condition, trial, result) per mission, the result's ``mse``,
    ``coverage95`` and ``z2`` curves (lists over steps 0..T) and ``distinct_cells``
    (cells the whole team visited)."""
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
                curves = {c: getattr(res, c).tolist() for c in ("mse", "coverage95", "z2")}
                out.append((cond, k, {**curves, "distinct_cells": len(np.unique(res.paths))}))
    return out


def run_experiment(
    world: World, config: ExperimentConfig, progress: bool = False
) -> ExperimentResult:
    """Run ``config.trials`` missions per condition and summarise them, in memory (the
    units and tables of a one-setting sweep, without its folder)."""
    from aslap.sweep.assembly import assemble
    from aslap.sweep.backends import BATCH, run_local
    from aslap.sweep.spec import make_setting

    t0 = time.perf_counter()
    check_supported(world, config.mission)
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

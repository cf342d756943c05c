"""Trials: many missions from random starts, under each condition, in lock-step batches
(the streams they draw from: :mod:`aslap.sim.streams`). Sweeps and experiments
(:mod:`aslap.sweep`) run these and keep their results."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from aslap.config import ExperimentConfig, MissionConfig
from aslap.sim.mission import run_mission, run_missions, team_sensors
from aslap.sim.streams import plan_rng, representative_trial, trial_rng, trial_starts
from aslap.world.scenario import World

IntArray = NDArray[np.int64]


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
    (cells the whole team visited); with a budget also :func:`budget_record`'s; with a
    goal its metrics' curves (``goal``) and, for a level set, p's reliability sums by
    step (``reliability``)."""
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
                doc = {**curves, "distinct_cells": len(np.unique(res.paths))}
                if res.budget is not None:
                    doc |= budget_record(res)
                if cfg.online_kernels != "off":
                    doc["refits"] = len(res.refits)
                if res.goal:  # a goal's metrics at every step, and p's reliability sums
                    doc["goal"] = {k: v.tolist() for k, v in res.goal.items()}
                if res.reliability:
                    doc["reliability"] = {str(t): r.tolist() for t, r in res.reliability.items()}
                out.append((cond, k, doc))
    return out


def budget_record(res) -> dict[str, Any]:
    """What a budgeted mission's unit keeps besides its curves: the team's mean distance
    travelled by each step (``distance``, metres, steps 0..T), each robot's distance
    and whether it ended on its recovery cell, and the step by which every robot's
    mission had ended (None: the horizon ended it)."""
    done = res.ended.all(axis=1)
    return {
        "distance": res.distance.mean(axis=1).tolist(),
        "robot_distance": res.distance[-1].tolist(),
        "ended_home": res.ended_home.tolist(),
        "ended_step": int(np.argmax(done)) if done.any() else None,
    }


def representative_missions(world: World, config: ExperimentConfig) -> tuple[int, dict]:
    """The trial of an experiment setting whose maps it writes (drawn from the seed), run
    again with its starts, noise and planner streams as the experiment ran it, under
    each condition with the belief recorded at every step: (trial, {condition:
    MissionResult})."""
    seed = config.scenario.seed
    trial = representative_trial(seed, config.trials)
    N = len(team_sensors(world.n_sensors, config.mission.robots_per_sensor))
    starts = trial_starts(world.grid.n_cells, N, config.trials, seed)[trial]
    results = {}
    for cond in config.conditions:
        cfg = dataclasses.replace(config.mission, correlation=cond == "correlation")
        results[cond] = run_mission(
            world, cfg, starts, trial_rng(seed, trial), plan_rng(seed, trial), record=True
        )
    return trial, results

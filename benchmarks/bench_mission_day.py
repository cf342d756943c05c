"""What g's error δ, latent samples and online kernels cost per team decision (issue 26).

Lac Hertel, models from the west half (455 cells), the default planner, 2 robots, 8
missions of 150 steps from the experiment's starts, one BLAS thread. Prints the mean
wall time of a decision (``MissionResult.step_seconds``: moves, readings, belief update)
for each setting, and the longest refit (the MAP fit and the belief built again).

    python benchmarks/bench_mission_day.py
"""

from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from aslap.config import MissionConfig, ScenarioConfig
from aslap.sim.mission import run_missions
from aslap.sim.streams import plan_rng, trial_rng, trial_starts
from aslap.world.scenario import build_world

SETTINGS = {
    "today (K = 0, δ off, kernels fixed)": {},
    "δ, K = 0": {"discrepancy": "survey"},
    "δ, K = 10": {"latent_samples": 10},
    "online kernels": {"online_kernels": "map"},
    "δ, K = 10, online kernels": {"latent_samples": 10, "online_kernels": "map"},
}


def main() -> None:
    world = build_world(ScenarioConfig(data="lac-hertel", fit_split="halves"))
    world.discrepancy_prior()
    B = 8
    starts = trial_starts(world.grid.n_cells, 2, B, 0)
    with threadpool_limits(1):
        for name, kw in SETTINGS.items():
            cfg = MissionConfig(**kw)
            tic = time.perf_counter()
            res = run_missions(
                world,
                cfg,
                starts,
                [trial_rng(0, k) for k in range(B)],
                [plan_rng(0, k) for k in range(B)],
            )
            wall = time.perf_counter() - tic
            step = np.mean([r.step_seconds.mean() for r in res]) * 1e3
            refits = [f["seconds"] for r in res for f in r.refits]
            longest = f"{max(refits):.3f} s ({len(refits)} refits)" if refits else "—"
            print(f"{name:32s} decision {step:6.1f} ms   longest refit {longest}   ({wall:.1f} s)")


if __name__ == "__main__":
    main()

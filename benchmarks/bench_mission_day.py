"""What g's error δ, latent samples and online kernels cost per team decision (issue 26).

Lac Hertel, models from the west half (455 cells), the default planner, 2 robots, 8
missions of 150 steps from the experiment's starts, each run alone (a live decision is
one mission's; missions with online kernels cannot batch), one BLAS thread. Prints the
mean and largest wall time of a decision (``MissionResult.step_seconds``: the latent
samples' choice, moves, readings, belief update, refits) for each setting, and the
longest refit (the MAP fit and the belief built again).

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
            res = [
                run_missions(world, cfg, starts[k : k + 1], [trial_rng(0, k)], [plan_rng(0, k)])[0]
                for k in range(B)
            ]
            wall = time.perf_counter() - tic
            steps = np.concatenate([r.step_seconds for r in res]) * 1e3
            refits = [f["seconds"] for r in res for f in r.refits]
            longest = f"{max(refits):.3f} s ({len(refits)} refits)" if refits else "—"
            print(
                f"{name:36s} decision mean {steps.mean():5.1f} ms, largest {steps.max():6.1f} ms"
                f"   longest refit {longest}   ({wall:.1f} s)"
            )


if __name__ == "__main__":
    main()

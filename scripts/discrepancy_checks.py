"""Quick checks behind docs/decisions.md, "Mission day": Lac Hertel with the models
learned on the west half.

    python scripts/discrepancy_checks.py [--trials 16]

1. g's own regression variance M(x) beyond its white noise (what makes δ = s·u wide
   where g extrapolates), median over the east and the west half's cells, after a
   mission of the default planner (trial 0).
2. δ's length-scale prior's width: trials 24.. (``--trials`` of them) with K = 10 under
   log-sds 0.5, 0.75 (the survey fit's default) and 1.0, the world's δ prior otherwise
   as fitted: mean MSE at steps 25 / 75 / 150 and the median 95 % coverage at 75 / 150.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
from threadpoolctl import threadpool_limits

from aslap.config import MissionConfig, ScenarioConfig
from aslap.sim.mission import run_mission, run_missions
from aslap.sim.streams import plan_rng, trial_rng, trial_starts
from aslap.world.scenario import build_world


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=16)
    args = ap.parse_args()
    world = build_world(ScenarioConfig(data="lac-hertel", fit_split="halves"))
    x = world.grid.centres[:, 0]
    east = x > np.median(x)
    starts = trial_starts(world.grid.n_cells, 2, 24 + args.trials, 0)
    with threadpool_limits(1):
        res = run_mission(world, MissionConfig(), starts[0], trial_rng(0, 0), plan_rng(0, 0))
        A = res.latent.var - res.latent.epistemic
        M = np.maximum(A - world.latent_map.noise, 0.0)
        print(f"M: median {np.median(M[east]):.4g} over the east, {np.median(M[~east]):.4g} west")
        prior = world.discrepancy_prior()
        trials = list(range(24, 24 + args.trials))
        for sd in (0.5, 0.75, 1.0):
            world.use_discrepancy_prior(dataclasses.replace(prior, length_log_sd=sd))
            out = run_missions(
                world,
                MissionConfig(latent_samples=10),
                starts[trials],
                [trial_rng(0, k) for k in trials],
                [plan_rng(0, k) for k in trials],
            )
            mse = np.array([r.mse for r in out])[:, [25, 75, 150]].mean(axis=0)
            cov = np.median(np.array([r.coverage95 for r in out])[:, [75, 150]], axis=0)
            print(
                f"length log-sd {sd}: mean MSE {' / '.join(f'{v:.4f}' for v in mse)}, "
                f"coverage {' / '.join(f'{v:.2f}' for v in cov)}"
            )
        world.use_discrepancy_prior(prior)


if __name__ == "__main__":
    main()

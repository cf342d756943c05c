"""Team-decision time of the lookahead planner at depth 2 and 3 on Lac Hertel.

    python scripts/depth_timing.py [--trials 10]

Missions alone (B = 1), one BLAS thread, the same random starts; prints the median and
95th percentile of the decision time (moves, readings, belief update, φ̂ everywhere) per
depth and condition. docs/results.md ("How far to look ahead") quotes it.
"""

from __future__ import annotations

import argparse

import numpy as np
from threadpoolctl import threadpool_limits

from aslap.config import MissionConfig, ScenarioConfig
from aslap.sim.mission import run_mission
from aslap.sim.streams import trial_rng, trial_starts
from aslap.world.scenario import build_world


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="lac-hertel")
    ap.add_argument("--trials", type=int, default=10)
    args = ap.parse_args()
    world = build_world(ScenarioConfig(data=args.data))
    starts = trial_starts(world.grid.n_cells, world.n_sensors, args.trials, 0)
    with threadpool_limits(1):
        for depth in (2, 3):
            for correlation in (True, False):
                cfg = MissionConfig(lookahead_depth=depth, correlation=correlation)
                secs = np.concatenate(
                    [
                        run_mission(world, cfg, starts[i], trial_rng(0, i)).step_seconds
                        for i in range(args.trials)
                    ]
                )
                print(
                    f"depth {depth}, {cfg.condition:12s}: median {1e3 * np.median(secs):.2f} ms, "
                    f"p95 {1e3 * np.percentile(secs, 95):.2f} ms"
                )


if __name__ == "__main__":
    main()

"""The team decisions of issue 25's targets, timed: one mission each, one BLAS thread,
the median over its steps of a decision (every robot's move, the readings, the belief
update and φ̂ at every cell, :attr:`MissionResult.step_seconds`).

    python benchmarks/bench_decisions.py --data lac-hertel
    PYTHONPATH=OLD/src python benchmarks/bench_decisions.py --data lac-hertel   # the code before

Rows: five sensor types (S = 5, the info-gain and lookahead planners, T = 50), 32 robots
on the default 455 cells (lookahead, T = 30), about 10 000 cells with 2 robots
(lookahead, T = 30).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from aslap.config import MissionConfig, ScenarioConfig
from aslap.sim.mission import run_mission, team_sensors
from aslap.sim.streams import plan_rng, trial_rng, trial_starts
from aslap.world.scenario import build_world

FIVE = ("temp_c", "ph", "spcond_u", "turbidity_ntu", "depth_m")  # as benchmarks/scaling.py
ROWS = [
    ("S = 5", {"observables": FIVE}, {"horizon": 50}, ("info-gain", "lookahead")),
    ("32 robots at 455 cells", {}, {"robots_per_sensor": 16, "horizon": 30}, ("lookahead",)),
    ("10 000 cells, 2 robots", {"cell_size": 2.1}, {"horizon": 30}, ("lookahead",)),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="lac-hertel")
    args = ap.parse_args()
    print("| decision | planner | water cells | robots | T | median ms | p95 ms | mission s |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for label, scenario, mission, planners in ROWS:
        world = build_world(ScenarioConfig(data=args.data, **scenario))
        for planner in planners:
            cfg = MissionConfig(planner=planner, **mission)
            N = len(team_sensors(world.n_sensors, cfg.robots_per_sensor))
            starts = trial_starts(world.grid.n_cells, N, 1, 0)[0]
            with threadpool_limits(1):
                t0 = time.perf_counter()
                res = run_mission(world, cfg, starts, trial_rng(0, 0), plan_rng(0, 0))
                wall = time.perf_counter() - t0
            ms = res.step_seconds * 1e3
            print(
                f"| {label} | {planner} | {world.grid.n_cells} | {N} | {cfg.horizon} | "
                f"{np.median(ms):.1f} | {np.percentile(ms, 95):.1f} | {wall:.1f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()

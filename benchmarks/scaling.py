"""Time per team decision against grid cells, robots, sensor types and horizon.

    python benchmarks/scaling.py --data lac-hertel

One mission per row, one BLAS thread, median and p95 of the decision times; the first
and the last ten steps are reported separately because the cost changes as cells are
measured (Ẑ narrows) and as observations accumulate (m grows).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from aslap.config import MissionConfig, ScenarioConfig
from aslap.sim.experiment import trial_rng, trial_starts
from aslap.sim.mission import run_mission, team_sensors
from aslap.world.scenario import build_world

ROWS = [
    # (label, scenario overrides, mission overrides)
    ("cells ≈ 455 (default)", {}, {}),
    ("cells ≈ 2500", {"cell_size": 4.2}, {}),
    ("cells ≈ 10000", {"cell_size": 2.1}, {"horizon": 20}),
    ("robots 8", {}, {"robots_per_sensor": 4}),
    ("robots 32", {}, {"robots_per_sensor": 16}),
    ("sensors 3", {"observables": ("temp_c", "ph", "spcond_u")}, {"horizon": 50}),
    ("horizon 600", {}, {"horizon": 600}),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="lac-hertel")
    ap.add_argument("--only", default=None, help="run rows whose label contains this")
    args = ap.parse_args()
    print(
        "| setting | water cells | robots | S | T | build s | first 10 steps ms (median) | "
        "last 10 steps ms (median) | all steps p95 ms | observations per field at T |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for label, scen, mis in ROWS:
        if args.only and args.only not in label:
            continue
        t0 = time.perf_counter()
        world = build_world(ScenarioConfig(data=args.data, **scen))
        build = time.perf_counter() - t0
        cfg = MissionConfig(**mis)
        N = len(team_sensors(world.n_sensors, cfg.robots_per_sensor))
        starts = trial_starts(world.grid.n_cells, N, 1, 0)[0]
        with threadpool_limits(1):
            res = run_mission(world, cfg, starts, trial_rng(0, 0))
        ms = res.step_seconds * 1e3
        m = len(res.observations[0][1])
        print(
            f"| {label} | {world.grid.n_cells} | {N} | {world.n_sensors} | {cfg.horizon} | "
            f"{build:.1f} | {np.median(ms[:10]):.2f} | {np.median(ms[-10:]):.2f} | "
            f"{np.percentile(ms, 95):.2f} | {m} |",
            flush=True,
        )


if __name__ == "__main__":
    main()

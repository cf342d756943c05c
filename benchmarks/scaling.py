"""Time per team decision against grid cells, robots, sensor types and horizon, for
each planner.

    python benchmarks/scaling.py --data lac-hertel [--planners lookahead,info-gain,paper]

One mission per row (run alone), one BLAS thread, median and p95 of the decision times
(moves, readings, belief update, φ̂ where the planner reads it); the first and the last
ten steps are reported separately because the cost changes as observations accumulate
(m grows). "GP form" is the posterior's representation the engine chose: V (whitened
cross-covariance, m × size), Σ (posterior covariance, size × size, once readings
outnumber twice the state), or sparse (inducing cells); "mission s" includes scoring
φ̂ against the truth at every cell and step (MSE and calibration).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from aslap.belief import DEFAULT_RULE, FormRule, Team, TeamBelief
from aslap.config import MissionConfig, ScenarioConfig
from aslap.sim.mission import run_mission
from aslap.sim.streams import plan_rng, trial_rng, trial_starts
from aslap.world.scenario import build_world

FIVE = ("temp_c", "ph", "spcond_u", "turbidity_ntu", "depth_m")
FINE = {"cell_size": 2.1}
MANY = {"robots_per_sensor": 16}
ROWS = [
    # (label, scenario overrides, mission overrides, force: None, "V" or "exact")
    ("cells ≈ 455 (default)", {}, {}, None),
    ("cells ≈ 2500", {"cell_size": 4.2}, {}, None),
    ("cells ≈ 10000", FINE, {}, None),
    ("cells ≈ 10000, robots 32", FINE, {**MANY, "horizon": 50}, None),
    ("cells ≈ 10000, robots 32, exact forced", FINE, {**MANY, "horizon": 50}, "exact"),
    ("robots 8", {}, {"robots_per_sensor": 4}, None),
    ("robots 32", {}, MANY, None),
    ("robots 32, V form forced", {}, MANY, "V"),
    ("sensors 3", {"observables": FIVE[:3]}, {}, None),
    ("sensors 4", {"observables": FIVE[:4]}, {"horizon": 50}, None),
    ("sensors 5", {"observables": FIVE}, {"horizon": 50}, None),
    ("horizon 600", {}, {"horizon": 600}, None),
]
FORMS = {"BatchGP": "V", "BatchCovarianceGP": "Σ", "BatchSparseGP": "sparse"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="lac-hertel")
    ap.add_argument("--only", default=None, help="run rows whose label contains this")
    ap.add_argument("--planners", default="lookahead,info-gain,paper")
    args = ap.parse_args()
    print(
        "| setting | planner | water cells | robots | S | T | GP form | build s | first 10 "
        "steps ms (median) | last 10 steps ms (median) | all steps p95 ms | mission s | "
        "observations per field at T | MSE at T |"
    )
    print("|---|---|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|")
    for label, scen, mis, force in ROWS:
        if args.only and args.only not in label:
            continue
        t0 = time.perf_counter()
        world = build_world(ScenarioConfig(data=args.data, **scen))
        build = time.perf_counter() - t0
        for planner in args.planners.split(","):
            run_row(world, label, planner, mis, force, build)


def run_row(world, label: str, planner: str, mis: dict, force, build: float) -> None:
    """Run one mission and print its row."""
    cfg = MissionConfig(planner=planner, **mis)
    team = Team.of(world, cfg.robots_per_sensor)
    starts = trial_starts(world.grid.n_cells, team.n_robots, 1, 0)[0]
    rule = FormRule(
        covariance_ratio=np.inf if force == "V" else DEFAULT_RULE.covariance_ratio,
        sparse_from_cells=np.inf if force in ("V", "exact") else DEFAULT_RULE.sparse_from_cells,
    )
    form = FORMS[type(TeamBelief(world, team, cfg, 1, rule=rule).fields[0]).__name__]
    with threadpool_limits(1):
        t0 = time.perf_counter()
        res = run_mission(world, cfg, starts, trial_rng(0, 0), plan_rng(0, 0), rule=rule)
        wall = time.perf_counter() - t0
    ms = res.step_seconds * 1e3
    m = len(res.observations[0][1])
    print(
        f"| {label} | {planner} | {world.grid.n_cells} | {team.n_robots} | {world.n_sensors} | "
        f"{cfg.horizon} | {form} | {build:.1f} | {np.median(ms[:10]):.2f} | "
        f"{np.median(ms[-10:]):.2f} | {np.percentile(ms, 95):.2f} | {wall:.2f} | {m} | "
        f"{res.mse[-1]:.4f} |",
        flush=True,
    )


if __name__ == "__main__":
    main()

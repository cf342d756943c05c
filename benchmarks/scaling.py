"""Time per team decision against grid cells, robots, sensor types and horizon.

    python benchmarks/scaling.py --data lac-hertel

One mission per row (run alone), one BLAS thread, median and p95 of the decision times;
the first and the last ten steps are reported separately because the cost changes as
observations accumulate (m grows). "GP form" is the exact posterior's representation the
engine chose: V (whitened cross-covariance, m × n) or Σ (posterior covariance, n × n,
once readings outnumber twice the cells); "mission s" includes the batched evaluation of
φ̂'s mean at every cell and step (the MSE curve).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from aslap.belief.fields import DEFAULT_RULE, FormRule, field_posterior
from aslap.config import MissionConfig, ScenarioConfig
from aslap.sim.experiment import trial_rng, trial_starts
from aslap.sim.mission import run_mission, team_sensors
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
    (
        "sensors 5 (Monte Carlo)",
        {"observables": FIVE},
        {"horizon": 3, "propagation": "monte-carlo"},
        None,
    ),
    ("horizon 600", {}, {"horizon": 600}, None),
]
FORMS = {"BatchGP": "V", "BatchCovarianceGP": "Σ", "BatchSparseGP": "sparse"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="lac-hertel")
    ap.add_argument("--only", default=None, help="run rows whose label contains this")
    args = ap.parse_args()
    print(
        "| setting | water cells | robots | S | T | GP form | build s | first 10 steps ms "
        "(median) | last 10 steps ms (median) | all steps p95 ms | mission s | "
        "observations per field at T | MSE at T |"
    )
    print("|---|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|")
    for label, scen, mis, force in ROWS:
        if args.only and args.only not in label:
            continue
        t0 = time.perf_counter()
        world = build_world(ScenarioConfig(data=args.data, **scen))
        build = time.perf_counter() - t0
        cfg = MissionConfig(**mis)
        N = len(team_sensors(world.n_sensors, cfg.robots_per_sensor))
        starts = trial_starts(world.grid.n_cells, N, 1, 0)[0]
        rule = FormRule(
            covariance_ratio=np.inf if force == "V" else DEFAULT_RULE.covariance_ratio,
            sparse_from_cells=np.inf if force in ("V", "exact") else DEFAULT_RULE.sparse_from_cells,
        )
        n = world.grid.n_cells
        cap = N + cfg.horizon * N * (world.n_sensors if cfg.correlation else 1)
        form = FORMS[type(field_posterior(world, 0, 1, cap // world.n_sensors, rule)).__name__]
        with threadpool_limits(1):
            t0 = time.perf_counter()
            res = run_mission(world, cfg, starts, trial_rng(0, 0), rule=rule)
            wall = time.perf_counter() - t0
        ms = res.step_seconds * 1e3
        m = len(res.observations[0][1])
        print(
            f"| {label} | {n} | {N} | {world.n_sensors} | {cfg.horizon} | {form} | "
            f"{build:.1f} | {np.median(ms[:10]):.2f} | {np.median(ms[-10:]):.2f} | "
            f"{np.percentile(ms, 95):.2f} | {wall:.2f} | {m} | {res.mse[-1]:.4f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()

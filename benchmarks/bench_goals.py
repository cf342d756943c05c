"""What planning for a goal costs per team decision (issue 27; target: ≤ 2× the map's).

Each planner (``lookahead``, ``info-gain``, ``paper``) with the goals ``map``, the level
set below the survey latent's 25th percentile and ``max``, on Lac Hertel and the synthetic
lake: 25 missions of 75 steps from the experiment's starts, run as one lock-step batch
(as an experiment runs them), one BLAS thread. A decision's time is
``MissionResult.step_seconds`` (the batch's step wall time over the missions: every
robot's move with the goal's scores, the readings, the belief update and φ̂; not the
goal's metrics against the truth), its mean over the missions and steps. Each setting
first runs one mission of 2 steps untimed (tables, caches). A planner's goals run
``--repeats`` times interleaved (map, level set, max, map, …) and each keeps its fastest
run: this machine's speed drifts by up to 1.5× between runs a minute apart, and the
fastest of interleaved runs is what the drift leaves alone.

    python benchmarks/bench_goals.py [--missions 25] [--horizon 75] [--repeats 3]
        [--lakes …] [--planners …] [--only-lookups]

First it times the fall of the misclassification itself: scipy's Owen's T against the
table that :func:`aslap.planning.goals.misclassification_fall` interpolates, per value,
and the table's one-off build.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
from scipy.special import owens_t
from threadpoolctl import threadpool_limits

from aslap.config import MissionConfig, ScenarioConfig
from aslap.planning import goals
from aslap.sim.mission import run_missions, team_sensors
from aslap.sim.streams import plan_rng, trial_rng, trial_starts
from aslap.world.scenario import build_world

LAKES = ("lac-hertel", "synthetic")
PLANNERS = ("lookahead", "info-gain", "paper")


def timed(world, cfg: MissionConfig, starts: np.ndarray) -> tuple[float, float, float]:
    """Mean ms of a decision per mission (``step_seconds``), the whole run's CPU ms per
    mission and step (scoring included; a check that needs no idle machine: CPU time
    hardly moves with load), and the run's wall seconds."""
    B = len(starts)
    rngs, plans = [trial_rng(0, k) for k in range(B)], [plan_rng(0, k) for k in range(B)]
    tic, cpu = time.perf_counter(), time.process_time()
    res = run_missions(world, cfg, starts, rngs, plans)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - tic
    step = float(np.mean([r.step_seconds for r in res]) * 1e3)
    return step, cpu * 1e3 / (B * cfg.horizon), wall


def lookups(values: int = 1_000_000) -> None:
    """µs per value of Owen's T and of the table's lookup, and the table's build."""
    rng = np.random.default_rng(0)
    h, share = rng.uniform(0, 3, values), rng.uniform(1e-6, 1, values)
    tic = time.perf_counter()
    goals._fall_table.cache_clear()
    goals._fall_table()
    build = time.perf_counter() - tic
    tic = time.perf_counter()
    owens_t(h, 1.0 / np.tan(np.arcsin(np.sqrt(share))))
    exact = (time.perf_counter() - tic) / values * 1e6
    tic = time.perf_counter()
    goals.misclassification_fall(h, share)
    table = (time.perf_counter() - tic) / values * 1e6
    print(f"Owen's T {exact:.3f} µs a value; the table {table:.3f} µs; its build {build:.2f} s")
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", type=int, default=25)
    ap.add_argument("--horizon", type=int, default=75)
    ap.add_argument("--lakes", default=",".join(LAKES))
    ap.add_argument("--planners", default=",".join(PLANNERS))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only-lookups", action="store_true")
    args = ap.parse_args()
    with threadpool_limits(1):
        lookups()
    if args.only_lookups:
        return
    print(
        "| lake | planner | goal | decision, ms | × map | run CPU per mission-step, ms | × map "
        "| wall s |"
    )
    print("|---|---|---|---:|---:|---:|---:|---:|")
    with threadpool_limits(1):
        for data in args.lakes.split(","):
            world = build_world(ScenarioConfig(data=data))
            q25 = np.percentile(world.survey.values[world.survey.latent], 25)
            goals = ("map", f"below:{round(float(q25), 4)}", "max")
            for planner in args.planners.split(","):
                cfgs = [MissionConfig(planner=planner, goal=g, horizon=args.horizon) for g in goals]
                N = len(team_sensors(world.n_sensors, cfgs[0].robots_per_sensor))
                starts = trial_starts(world.grid.n_cells, N, args.missions, 0)
                for cfg in cfgs:
                    timed(world, replace(cfg, horizon=2), starts[:1])  # warm: tables, caches
                best = [(np.inf, np.inf, 0.0)] * len(cfgs)
                for _ in range(args.repeats):
                    for i, cfg in enumerate(cfgs):
                        run = timed(world, cfg, starts)
                        best[i] = min(best[i], run)
                base = best[0]
                for goal, (step, cpu, wall) in zip(goals, best, strict=True):
                    print(
                        f"| {data} | {planner} | {goal} | {step:.2f} | {step / base[0]:.2f} | "
                        f"{cpu:.2f} | {cpu / base[1]:.2f} | {wall:.1f} |",
                        flush=True,
                    )


if __name__ == "__main__":
    main()

"""Benchmark: the engine against the straightforward baseline, and the full experiment.

    python benchmarks/bench_engine.py --data lac-hertel            # everything
    python benchmarks/bench_engine.py --skip-baseline --skip-experiment

Prints, on this machine (its core count is printed first), for each planner of
``--planners`` (default: all):
1. per-decision latency of the engine (median, p95) over ``--latency-trials`` missions
   per condition, each mission run alone, one BLAS thread; a decision is every robot's
   move, the readings, the belief update and φ̂ where the planner reads it (at its
   candidates, or at every cell for the sensor-aware planners); the scoring against the
   truth (MSE and calibration at every cell) is not part of it but is in the mission
   time;
2. per-mission time in a batch of ``--batch`` missions run in lock-step (as
   ``aslap experiment`` runs them);
3. the full ``aslap experiment --planner P`` command: wall time and peak RSS of its
   process tree.
Then, for the paper's planner only (what the baseline implements):
4. per-mission time of the baseline (benchmarks/baseline.py) against the engine on the
   same starts, and the agreement of their MSE on the engine's own observations at
   checkpoints (differences are Monte Carlo noise).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parent))

from baseline import BaselineBelief, run_baseline_mission, sklearn_latent_map  # noqa: E402

from aslap.config import MissionConfig, ScenarioConfig  # noqa: E402
from aslap.sim.mission import run_mission, run_missions, team_sensors  # noqa: E402
from aslap.sim.streams import plan_rng, trial_rng, trial_starts  # noqa: E402
from aslap.world.scenario import build_world  # noqa: E402

CHECKPOINTS = (0, 10, 25, 50, 100, 150)


def tree_rss_kib(pid: int) -> int:
    """Resident memory of a process and all its descendants (Linux /proc)."""
    parents: dict[int, int] = {}
    rss: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text().rsplit(")", 1)[1].split()
            status = (d / "status").read_text()
        except OSError:
            continue
        parents[int(d.name)] = int(stat[1])
        for line in status.splitlines():
            if line.startswith("VmRSS:"):
                rss[int(d.name)] = int(line.split()[1])
    total, stack = 0, [pid]
    while stack:
        p = stack.pop()
        total += rss.get(p, 0)
        stack.extend(c for c, pp in parents.items() if pp == p)
    return total


def full_experiment(data: str, planner: str) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        cmd = ["experiment", "--data", data, "--planner", planner, "--out", out]
        proc = subprocess.Popen([sys.executable, "-m", "aslap", *cmd], stdout=subprocess.DEVNULL)
        peak = 0
        stop = threading.Event()

        def sample():
            nonlocal peak
            while not stop.is_set():
                peak = max(peak, tree_rss_kib(proc.pid))
                time.sleep(0.05)

        th = threading.Thread(target=sample, daemon=True)
        th.start()
        rc = proc.wait()
        stop.set()
        th.join()
        wall = time.perf_counter() - t0
    if rc != 0:
        raise SystemExit(f"aslap experiment failed with status {rc}")
    return wall, peak / 1024**2


def replay_mse(world, res, samples: int, rng) -> dict[int, float]:
    """Baseline belief from the engine's readings and pseudo-observations at each
    checkpoint step (the counts per step are fixed by the team and condition)."""
    g_gp = sklearn_latent_map(world)
    out = {}
    S = world.n_sensors
    N = len(res.sensors)
    n_s = N // S
    corr = res.condition == "correlation" and S > 1
    logs = res.observations
    for t in CHECKPOINTS:
        if t >= len(res.mse):
            continue
        base = BaselineBelief(world, g_gp, samples)
        for s in range(S):
            k = n_s * (t + 1) + (N - n_s) * t * corr
            X, y, nz = (a[:k] for a in logs[s])
            base.obs[s] = (list(X), list(y), list(nz))
        mean, _, _ = base.latent(rng)
        out[t] = float(np.mean((mean - world.latent_truth) ** 2))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="lac-hertel")
    ap.add_argument("--planners", default="paper,info-gain,lookahead")
    ap.add_argument("--latency-trials", type=int, default=10)
    ap.add_argument("--baseline-trials", type=int, default=1)
    ap.add_argument("--samples", type=int, default=64, help="Monte Carlo samples per cell")
    ap.add_argument("--horizon", type=int, default=150)
    ap.add_argument("--batch", type=int, default=25, help="missions per lock-step batch")
    ap.add_argument("--skip-baseline", action="store_true")
    ap.add_argument("--skip-experiment", action="store_true")
    args = ap.parse_args()
    print(f"cores: {os.cpu_count()}, data: {args.data}")

    t0 = time.perf_counter()
    world = build_world(ScenarioConfig(data=args.data))
    print(f"world: {world.grid.n_cells} cells, built in {time.perf_counter() - t0:.2f} s")
    N = len(team_sensors(world.n_sensors, 1))
    trials = max(args.latency_trials, args.baseline_trials, args.batch)
    starts = trial_starts(world.grid.n_cells, N, trials, 0)

    def config(planner: str, corr: bool) -> MissionConfig:
        return MissionConfig(horizon=args.horizon, correlation=corr, planner=planner)

    for planner in args.planners.split(","):
        with threadpool_limits(1):
            for corr in (True, False):
                c = config(planner, corr)
                steps = []
                for k in range(args.latency_trials):
                    res = run_mission(world, c, starts[k], trial_rng(0, k), plan_rng(0, k))
                    steps.append(res.step_seconds)
                st = np.concatenate(steps) * 1e3
                rngs = [trial_rng(0, k) for k in range(args.batch)]
                plans = [plan_rng(0, k) for k in range(args.batch)]
                t = time.perf_counter()
                run_missions(world, c, starts[: args.batch], rngs, plans)
                batched = (time.perf_counter() - t) / args.batch
                print(
                    f"{planner:10s} {c.condition:12s} decision (alone) median {np.median(st):.2f} "
                    f"ms, p95 {np.percentile(st, 95):.2f} ms; per mission in a batch of "
                    f"{args.batch}: {batched:.3f} s",
                    flush=True,
                )
        if not args.skip_experiment:
            wall, peak = full_experiment(args.data, planner)
            print(
                f"{planner:10s} aslap experiment --data {args.data}: {wall:.1f} s wall, "
                f"peak RSS {peak:.2f} GiB",
                flush=True,
            )

    if not args.skip_baseline:
        for k in range(args.baseline_trials):
            for corr in (True, False):
                # The paper's Algorithm 1 as written: its planner, pseudo-readings with
                # independent errors (what the baseline's GP can represent).
                c = dataclasses.replace(config("paper", corr), pseudo_errors="visit")
                t = time.perf_counter()
                run_baseline_mission(world, c, starts[k], trial_rng(0, k), args.samples)
                tb = time.perf_counter() - t
                with threadpool_limits(1):
                    t = time.perf_counter()
                    res = run_mission(world, c, starts[k], trial_rng(0, k))
                    te = time.perf_counter() - t
                    rngs = [trial_rng(0, j) for j in range(args.batch)]
                    t = time.perf_counter()
                    run_missions(world, c, starts[: args.batch], rngs)
                    tbatch = (time.perf_counter() - t) / args.batch
                print(
                    f"trial {k} {res.condition:12s} baseline {tb:8.2f} s  engine alone {te:.3f} s "
                    f"(ratio {tb / te:5.0f}x)  in a batch {tbatch:.4f} s "
                    f"(ratio {tb / tbatch:5.0f}x)"
                )
                rep = replay_mse(world, res, args.samples, np.random.default_rng(k))
                diffs = ", ".join(f"t={t}: {res.mse[t]:.5f} vs {m:.5f}" for t, m in rep.items())
                print(f"    MSE engine vs baseline on the engine's observations: {diffs}")


if __name__ == "__main__":
    main()

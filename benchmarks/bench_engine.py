"""Benchmark: the engine against the straightforward baseline, and the full experiment.

    python benchmarks/bench_engine.py --data lac-hertel            # everything
    python benchmarks/bench_engine.py --skip-baseline --skip-experiment

Prints, on this machine (its core count is printed first):
1. per-decision latency of the engine (median, p95) over ``--latency-trials`` missions
   per condition, each mission run alone, one BLAS thread; a decision is the belief
   update, φ̂ where the planner reads it and every robot's move (the MSE curve's φ̂ means
   at every cell are evaluated after the mission, batched, and counted in the mission
   time, not in the decision);
2. per-mission time of the baseline (benchmarks/baseline.py) and of the engine on the
   same starts, the engine both alone and in a batch of ``--batch`` missions run in
   lock-step (as ``aslap experiment`` runs them), and the ratios;
3. agreement: the baseline's belief rebuilt from the engine's own observations at
   checkpoints, its MSE against the engine's (differences are Monte Carlo noise);
4. the full ``aslap experiment`` command: wall time and peak RSS of its process tree.
"""

from __future__ import annotations

import argparse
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
from aslap.sim.experiment import trial_rng, trial_starts  # noqa: E402
from aslap.sim.mission import run_mission, run_missions, team_sensors  # noqa: E402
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


def full_experiment(data: str) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "aslap", "experiment", "--data", data, "--out", out],
            stdout=subprocess.DEVNULL,
        )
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
    cfg = MissionConfig(horizon=args.horizon)
    N = len(team_sensors(world.n_sensors, cfg.robots_per_sensor))
    starts = trial_starts(
        world.grid.n_cells, N, max(args.latency_trials, args.baseline_trials, args.batch), 0
    )

    steps, per_mission, results = [], [], {}
    with threadpool_limits(1):
        for k in range(args.latency_trials):
            for corr in (True, False):
                c = MissionConfig(horizon=args.horizon, correlation=corr)
                t = time.perf_counter()
                res = run_mission(world, c, starts[k], trial_rng(0, k))
                per_mission.append(time.perf_counter() - t)
                steps.append(res.step_seconds)
                results[(k, corr)] = res
    st = np.concatenate(steps) * 1e3
    print(
        f"engine, missions alone: {len(per_mission)} missions, {np.mean(per_mission):.3f} s per "
        f"mission; decision median {np.median(st):.3f} ms, p95 {np.percentile(st, 95):.3f} ms"
    )
    batched = {}
    with threadpool_limits(1):
        for corr in (True, False):
            c = MissionConfig(horizon=args.horizon, correlation=corr)
            rngs = [trial_rng(0, k) for k in range(args.batch)]
            t = time.perf_counter()
            run_missions(world, c, starts[: args.batch], rngs)
            batched[corr] = (time.perf_counter() - t) / args.batch
            print(
                f"engine, batch of {args.batch} ({c.condition}): {batched[corr]:.4f} s per mission"
            )

    if not args.skip_baseline:
        for k in range(args.baseline_trials):
            for corr in (True, False):
                c = MissionConfig(horizon=args.horizon, correlation=corr)
                t = time.perf_counter()
                run_baseline_mission(world, c, starts[k], trial_rng(0, k), args.samples)
                tb = time.perf_counter() - t
                with threadpool_limits(1):
                    t = time.perf_counter()
                    res = run_mission(world, c, starts[k], trial_rng(0, k))
                    te = time.perf_counter() - t
                print(
                    f"trial {k} {res.condition:12s} baseline {tb:8.2f} s  engine alone {te:.3f} s "
                    f"(ratio {tb / te:5.0f}x)  in a batch {batched[corr]:.4f} s "
                    f"(ratio {tb / batched[corr]:5.0f}x)"
                )
                rep = replay_mse(world, res, args.samples, np.random.default_rng(k))
                diffs = ", ".join(f"t={t}: {res.mse[t]:.5f} vs {m:.5f}" for t, m in rep.items())
                print(f"    MSE engine vs baseline on the engine's observations: {diffs}")

    if not args.skip_experiment:
        wall, peak = full_experiment(args.data)
        print(f"aslap experiment --data {args.data}: {wall:.1f} s wall, peak RSS {peak:.2f} GiB")


if __name__ == "__main__":
    main()

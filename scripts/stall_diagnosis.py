"""Why the paper's planner stalls without h_s: a measurement, not a story.

The paper's planner (``--planner paper``) is measured here; the sensor-aware planners
do not stall (docs/results.md).

For each trial of each condition, look at the last 20 steps: how many distinct cells
each robot visits, how often it steps back to where it was two steps before, and, at
those cells, the final posterior variance of its own field and of the field it cannot
measure (as a fraction of that field's prior variance; with h_s the belief includes the
pseudo-readings).

    python scripts/stall_diagnosis.py --data lac-hertel --trials 50
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from aslap.config import MissionConfig, ScenarioConfig
from aslap.sim.mission import run_mission
from aslap.sim.streams import trial_rng, trial_starts
from aslap.world.scenario import build_world


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="synthetic")
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--objective", default="total")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    world = build_world(ScenarioConfig(data=args.data, seed=args.seed))
    base = MissionConfig(planner="paper", objective=args.objective)
    starts = trial_starts(world.grid.n_cells, world.n_sensors, args.trials, args.seed)
    print(f"{args.data}: {args.trials} trials, T={base.horizon}, objective {args.objective}")
    print("condition     distinct(last 20)  back-steps  own var/prior  other var/prior")
    for cond in (False, True):
        cfg = dataclasses.replace(base, correlation=cond)
        distinct, back, own, other = [], [], [], []
        for k in range(args.trials):
            res = run_mission(world, cfg, starts[k], trial_rng(args.seed, k))
            # Ẑ at the end of the mission: readings and, with h_s, pseudo-readings.
            var = res.field_variance.T  # (n, S)
            tail = res.paths[-20:]
            for r, s in enumerate(res.sensors):
                cells = np.unique(tail[:, r])
                distinct.append(len(cells))
                back.append(np.mean(tail[2:, r] == tail[:-2, r]))
                prior = np.array([m.kernel.amplitude for m in world.spatial])
                rel = var[cells] / prior
                own.append(rel[:, s].mean())
                other.append(np.delete(rel, s, axis=1).mean())
        name = "correlation" if cond else "independent"
        print(
            f"{name:12s}  {np.median(distinct):17.1f}  {np.mean(back):10.2f}  "
            f"{np.mean(own):13.3f}  {np.mean(other):15.3f}"
        )


if __name__ == "__main__":
    main()

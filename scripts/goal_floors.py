"""The goals' floors: what the goal's metrics would be if the team knew every observable
exactly, φ̂ = g(Z) at every cell (the oracle of the MSE's floor, ``World.oracle_floor``).
No sampling of the observables can do better, so a planner's misclassified share or
location error is only as good as its distance above these.

    python scripts/goal_floors.py

prints, for the level sets at the survey latent's 25th and 50th percentiles and for the
maximum and minimum of the goals sweeps (docs/sweeps/goals-*.toml), the floor on each lake.
"""

from __future__ import annotations

import numpy as np

from aslap.config import ScenarioConfig
from aslap.world.metrics import extreme_metrics, level_set_metrics
from aslap.world.scenario import build_world

#: The sweeps' level-set VALUEs (the survey latent's 25th and 50th percentiles).
VALUES = {"lac-hertel": (134.2225, 141.985), "synthetic": (-0.6246, 0.3437)}


def floors(lake: str) -> list[tuple[str, str, float]]:
    """(goal, metric, floor) of one lake: g's mean at the true observables, scored as the
    missions' beliefs are (p at 0 or 1 where the oracle is certain)."""
    world = build_world(ScenarioConfig(data=lake))
    oracle, _ = world.latent_map.predict(world.truth)
    scale = world.scalers[world.latent]
    rows = []
    for value in VALUES[lake]:
        tau = float(scale.transform(value))
        event = world.latent_truth < tau
        p = (oracle < tau).astype(np.float64)[None, :]
        rows.append(
            (f"below:{value:g}", "misclassified_share", float(level_set_metrics(event, p)[0, 0]))
        )
    for kind, upper in (("max", True), ("min", False)):
        dist, regret = extreme_metrics(
            world.grid.centres, world.latent_truth, oracle[None, :], upper
        )
        rows.append((kind, "location_error_m", float(dist[0])))
        rows.append((kind, "regret", float(regret[0] * scale.span)))
    return rows


def main() -> None:
    print("| lake | goal | metric | floor (φ̂ = g(true Z)) |")
    print("|---|---|---|---:|")
    for lake in VALUES:
        for goal, metric, value in floors(lake):
            print(f"| {lake} | {goal} | {metric} | {value:.4g} |")


if __name__ == "__main__":
    main()

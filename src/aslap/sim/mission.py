"""One mission of a heterogeneous team: the paper's Algorithm 1.

    1  initialise φ̂, Ẑ
    2  measure Z(x_0)
    3  Ẑ ← update(Z(x_0))                 4  φ̂ ← g(Ẑ)
    5  for t = 1..T:
    6    for each robot r (sensor s):
    7      x_t ← argmax of the objective over r's neighbour cells
    8      z_t = sense(s, x_t)
    9      h_s ← refine(x_t, z_t)        (co-located readings of other sensors)
   11    Ẑ(x_t) = h_s(z_t) for every robot   (condition "correlation" only)
   12    Ẑ ← update(Z(x_t))                13  φ̂ ← g(Ẑ)

By default every robot of a step chooses from the belief of the previous step (line 7
for all robots, then lines 8–13), as the pseudocode reads. ``team_update="sequential"``
runs lines 7–13 robot by robot instead, so each robot's choice already accounts for the
readings (and h_s pseudo-observations) of the robots that moved before it in the step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from aslap.belief import TeamBelief
from aslap.config import MissionConfig
from aslap.errors import InputError, NumericalError
from aslap.eval.metrics import mse_per_row
from aslap.models.correlation import CorrelationModel
from aslap.models.latent_map import latent_means
from aslap.models.propagation import LatentBelief
from aslap.planning.objectives import make_objective
from aslap.planning.planners import MyopicPlanner, Planner
from aslap.world.scenario import World

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


def check_supported(world: World, config: MissionConfig) -> None:
    """Refuse, with a clear message, settings this engine cannot run in useful time."""
    if config.propagation == "quadrature" and world.latent_map.table_ is None:
        raise InputError(
            f"--propagation quadrature supports at most 3 observables (g is tabulated for "
            f"S ≤ 3), got {world.n_sensors}: {', '.join(world.observables)}; choose fewer "
            "observables or --propagation monte-carlo (slow)"
        )


def team_sensors(n_sensors: int, robots_per_sensor: int) -> IntArray:
    """Sensor type of each robot, shape (N,) with N = S · N_s: robots 0..N_s-1 carry
    sensor 0, the next N_s sensor 1, and so on."""
    return np.repeat(np.arange(n_sensors, dtype=np.int64), robots_per_sensor)


@dataclass(frozen=True)
class MissionResult:
    """What one mission did and how well φ̂ matched the truth.

    Attributes
    ----------
    sensors : ndarray of shape (N,)
        Sensor type of each robot.
    paths : ndarray of shape (T+1, N)
        Water-cell index of every robot at steps 0..T.
    readings : ndarray of shape (T+1, N)
        Each robot's (noisy, normalised) reading at each step.
    mse : ndarray of shape (T+1,)
        MSE of φ̂'s mean against the latent truth over all water cells, steps 0..T.
    latent : LatentBelief
        φ̂ at the end of the mission.
    condition : str
        ``"correlation"`` or ``"independent"``.
    step_seconds : ndarray of shape (T,)
        Wall time of each team decision (moves, readings, belief update, φ̂).
    observations : tuple of (X, y, noise) per field
        Everything each field's GP was conditioned on, in order (readings and h_s
        pseudo-observations): positions (m, 2), values (m,), noise variances (m,).
    """

    sensors: IntArray
    paths: IntArray
    readings: Array
    mse: Array
    latent: LatentBelief
    condition: str
    step_seconds: Array
    observations: tuple[tuple[Array, Array, Array], ...]


def run_mission(
    world: World,
    config: MissionConfig,
    starts: IntArray,
    rng: np.random.Generator,
    planner: Planner | None = None,
) -> MissionResult:
    """Run Algorithm 1 from the given start cells.

    Parameters
    ----------
    starts : ndarray of shape (N,)
        Start water cell of each robot, N = S · ``config.robots_per_sensor``.
    rng : numpy.random.Generator
        Draws sensor noise (and Monte Carlo samples, if used).
    planner : Planner, optional
        Defaults to the paper's :class:`MyopicPlanner`.
    """
    check_supported(world, config)
    S = world.n_sensors
    sensors = team_sensors(S, config.robots_per_sensor)
    starts = np.asarray(starts, dtype=np.int64)
    if starts.shape != sensors.shape:
        raise ValueError(
            f"starts must have shape ({len(sensors)},) (S·N_s robots), got {starts.shape}"
        )
    n = world.grid.n_cells
    if (starts < 0).any() or (starts >= n).any():
        raise ValueError(f"start cells must be water-cell indices in 0..{n - 1}")
    planner = planner if planner is not None else MyopicPlanner()
    objective = make_objective(config.objective)
    use_h = config.correlation and S > 1
    h: list[CorrelationModel] = list(world.correlations)
    noise = np.array([m.noise for m in world.spatial])
    noise_sd = np.sqrt(noise) if config.sensor_noise else np.zeros(S)

    belief = TeamBelief(world, config.propagation, config.quadrature_points, config.mc_samples)
    T = config.horizon
    paths = np.empty((T + 1, len(sensors)), dtype=np.int64)
    readings = np.empty((T + 1, len(sensors)))
    seen: list[dict[int, float]] = [{} for _ in range(S)]  # real readings per field, by cell

    def sense(cells: IntArray, kinds: IntArray) -> Array:
        return world.truth[cells, kinds] + noise_sd[kinds] * rng.standard_normal(len(cells))

    # Lines 2–4: first measurements, Ẑ and φ̂.
    pos = starts.copy()
    z = sense(pos, sensors)
    for s in range(S):
        mine = np.flatnonzero(sensors == s)
        belief.observe_many(s, pos[mine], z[mine], np.full(len(mine), noise[s]))
        for r in mine:
            seen[s][int(pos[r])] = z[r]
    latent = belief.latent(rng)
    paths[0], readings[0] = pos, z
    # φ̂ of every step, kept so its means (the MSE curve) are computed in one batch at the
    # end: the decisions themselves only read variances at candidate cells.
    latents = [latent]

    # Who moves on the same belief: the whole team (the paper's Algorithm 1), or one robot
    # after another, each seeing the readings of those before it in the step.
    if config.team_update == "sequential":
        groups = [np.array([r]) for r in range(len(sensors))]
    else:
        groups = [np.arange(len(sensors))]
    z = np.empty(len(sensors))
    step_seconds = np.empty(T)
    for t in range(1, T + 1):
        tic = time.perf_counter()
        for group in groups:
            # Line 7 for every robot of the group, from the same belief; the objective is
            # evaluated at the candidate cells only.
            current = latent
            pos[group] = planner.choose(
                lambda cells, lat=current: objective(lat, cells), pos[group], world.grid
            )
            z[group] = sense(pos[group], sensors[group])  # line 8
            pairs: list[list[tuple[float, int, float]]] = [[] for _ in range(S)]
            for r in group:
                s, c = int(sensors[r]), int(pos[r])
                if config.refine and use_h:
                    # Line 9: co-located readings of other sensors (this or earlier steps).
                    for s2 in range(S):
                        if s2 != s and c in seen[s2]:
                            pairs[s].append((z[r], s2, seen[s2][c]))
                            pairs[s2].append((seen[s2][c], s, z[r]))
                seen[s][c] = z[r]
            for s in range(S):
                if pairs[s]:
                    h[s] = h[s].refine(pairs[s])
            # Lines 11–12, gathered per field and applied as one block update each.
            cells: list[list[int]] = [[] for _ in range(S)]
            values: list[list[float]] = [[] for _ in range(S)]
            noises: list[list[float]] = [[] for _ in range(S)]
            for s in range(S):
                mine = group[sensors[group] == s]
                if not len(mine):
                    continue
                if use_h:
                    # Line 11: pseudo-observations of the other fields from the readings.
                    mean, var = h[s].predict(z[mine])
                    for j, s2 in enumerate(h[s].targets_):
                        cells[s2].extend(pos[mine].tolist())
                        values[s2].extend(mean[:, j].tolist())
                        noises[s2].extend(var[:, j].tolist())
                cells[s].extend(pos[mine].tolist())  # line 12
                values[s].extend(z[mine].tolist())
                noises[s].extend([noise[s]] * len(mine))
            for s in range(S):
                if cells[s]:
                    belief.observe_many(
                        s, np.array(cells[s]), np.array(values[s]), np.array(noises[s])
                    )
            latent = belief.latent(rng)  # line 13
        step_seconds[t - 1] = time.perf_counter() - tic
        paths[t], readings[t] = pos, z
        latents.append(latent)
    mse = mse_per_row(world.latent_truth, latent_means(latents))
    if not np.isfinite(mse).all():
        step = int(np.flatnonzero(~np.isfinite(mse))[0])
        raise NumericalError(f"the latent belief has non-finite values at step {step}")
    observations = tuple(f.observations for f in belief.fields)
    return MissionResult(
        sensors, paths, readings, mse, latent, config.condition, step_seconds, observations
    )

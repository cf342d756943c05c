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

from aslap.config import MissionConfig
from aslap.errors import InputError, NumericalError
from aslap.eval.metrics import mse_per_row
from aslap.gp.batch import BatchCovarianceGP, BatchGP
from aslap.gp.sparse import BatchSparseGP
from aslap.models.correlation import CorrelationModel
from aslap.models.latent_map import LatentMap, TabulatedLatent
from aslap.models.propagation import LatentBelief, LatentMoments, monte_carlo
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


def check_team(world: World, config: MissionConfig) -> None:
    """Refuse settings the engine cannot run: see :func:`check_supported`, and a team
    larger than the water cells."""
    check_supported(world, config)
    S, n = world.n_sensors, world.grid.n_cells
    N = S * config.robots_per_sensor
    if N > n:
        raise InputError(
            f"{N} robots (S·N_s = {S}·{config.robots_per_sensor}) but only {n} water cells; "
            "use fewer robots per sensor or a finer grid"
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
    starts = np.asarray(starts, dtype=np.int64)
    return run_missions(world, config, starts[None, :], [rng], planner)[0]


class _BatchLatent:
    """φ̂ of B missions at one step, read where needed (see :class:`TabulatedLatent`)."""

    def __init__(self, g: LatentMap, zmean: Array, zsd: Array):
        self.g, self.zmean, self.zsd = g, zmean, zsd  # (B, S, n)
        self._means: Array | None = None

    def at(self, cells: IntArray) -> LatentMoments:
        """φ̂ at cells (B, M) of each mission: arrays of shape (B, M)."""
        B, M = cells.shape
        bi = np.arange(B)[:, None]
        mu = self.zmean[bi, :, cells].transpose(2, 0, 1).reshape(-1, B * M)  # (S, B·M)
        sd = self.zsd[bi, :, cells].transpose(2, 0, 1).reshape(-1, B * M)
        E = self.g.expectations_
        where = E.locate(np.ascontiguousarray(mu), np.ascontiguousarray(sd))
        m1, m2, ev = (E.expect(c, where).reshape(B, M) for c in range(3))
        epi = np.maximum(m2 - m1 * m1, 0.0)
        var = np.maximum(ev, self.g.noise) + epi
        if not np.isfinite(var).all():
            raise NumericalError("the latent belief has non-finite values")
        return LatentMoments(self.g.model_.mean + m1, var, epi)

    def means(self) -> Array:
        """φ̂'s mean at every cell of every mission, shape (B, n), in one lookup."""
        if self._means is None:
            B, S, n = self.zmean.shape
            E = self.g.expectations_
            mu = self.zmean.transpose(1, 0, 2).reshape(S, B * n)
            sd = self.zsd.transpose(1, 0, 2).reshape(S, B * n)
            self._means = (self.g.model_.mean + E.expect(0, E.locate(mu, sd))).reshape(B, n)
        return self._means

    def mission(self, b: int) -> LatentBelief:
        out = TabulatedLatent(self.g, self.zmean[b], self.zsd[b])
        out._mean = self.means()[b]
        return out


class _ListLatent:
    """φ̂ of B missions given as one full belief each (Monte Carlo propagation)."""

    def __init__(self, parts: list[LatentMoments]):
        self.parts = parts

    def at(self, cells: IntArray) -> LatentMoments:
        rows = [p.at(c) for p, c in zip(self.parts, cells, strict=True)]
        return LatentMoments(*(np.stack([getattr(r, f) for r in rows]) for f in _FIELDS))

    def means(self) -> Array:
        return np.stack([p.mean for p in self.parts])

    def mission(self, b: int) -> LatentBelief:
        return self.parts[b]


_FIELDS = ("mean", "var", "epistemic")


def run_missions(
    world: World,
    config: MissionConfig,
    starts: IntArray,
    rngs: list[np.random.Generator],
    planner: Planner | None = None,
) -> list[MissionResult]:
    """Run Algorithm 1 for B independent missions at once (one per row of ``starts``).

    Mission b draws its noise from ``rngs[b]`` exactly as it would alone, so its result
    does not depend on which missions it is batched with. The missions advance in
    lock-step so that every numpy call (belief updates, candidate scores, φ̂) covers all B
    of them. ``step_seconds`` of each result is the batch's step wall time divided by B.

    Parameters
    ----------
    starts : ndarray of shape (B, N)
    rngs : list of B numpy.random.Generator
    """
    S = world.n_sensors
    sensors = team_sensors(S, config.robots_per_sensor)
    N = len(sensors)
    starts = np.asarray(starts, dtype=np.int64)
    if starts.ndim != 2 or starts.shape[1] != N:
        raise ValueError(f"starts must have shape ({N},) (S·N_s robots), got {starts.shape[1:]}")
    B = len(starts)
    if len(rngs) != B:
        raise ValueError(f"need one generator per mission: {B} missions, {len(rngs)} generators")
    n = world.grid.n_cells
    check_team(world, config)
    if (starts < 0).any() or (starts >= n).any():
        raise ValueError(f"start cells must be water-cell indices in 0..{n - 1}")
    planner = planner if planner is not None else MyopicPlanner()
    objective = make_objective(config.objective)
    use_h = config.correlation and S > 1
    h = [list(world.correlations) for _ in range(B)]
    noise = np.array([m.noise for m in world.spatial])
    noise_sd = np.sqrt(noise) if config.sensor_noise else np.zeros(S)
    T = config.horizon
    g = world.latent_map
    tabulated = config.propagation == "quadrature" and g.table_ is not None

    # Per field: which robots' readings (and, with h_s, pseudo-observations from which
    # other robots) condition it at a step. Fixed for the mission, the same for every b.
    def sources(group: IntArray) -> list[tuple[IntArray, IntArray]]:
        out = []
        for s in range(S):
            own = group[sensors[group] == s]
            other = group[sensors[group] != s] if use_h else group[:0]
            out.append((own, other))
        return out

    # Readings per field over the mission: its robots' first readings, then at every step
    # its robots' readings and the pseudo-observations from the other robots.
    capacity = [
        int((sensors == s).sum()) + T * (len(own) + len(other))
        for s, (own, other) in enumerate(sources(np.arange(N)))
    ]
    gps = [_field_gp(world, s, B, capacity[s]) for s in range(S)]
    paths = np.empty((T + 1, B, N), dtype=np.int64)
    readings = np.empty((T + 1, B, N))
    seen: list[list[dict[int, float]]] = [[{} for _ in range(S)] for _ in range(B)]

    def sense(b: int, cells: IntArray, kinds: IntArray) -> Array:
        return world.truth[cells, kinds] + noise_sd[kinds] * rngs[b].standard_normal(len(cells))

    def latent_now() -> _BatchLatent | _ListLatent:
        zmean = np.stack([f.mean for f in gps], axis=1)  # (B, S, n)
        zsd = np.sqrt(np.stack([f.var for f in gps], axis=1))
        if tabulated:
            return _BatchLatent(g, zmean, zsd)
        parts = []
        for b in range(B):
            zm, zv = zmean[b].T, zsd[b].T ** 2
            if config.propagation == "quadrature":
                parts.append(g.moments(zm, zv, config.quadrature_points))
            else:
                parts.append(monte_carlo(zm, zv, g.predict_fast, config.mc_samples, rngs[b]))
        return _ListLatent(parts)

    # Lines 2–4: first measurements, Ẑ and φ̂.
    pos = starts.copy()
    z = np.stack([sense(b, pos[b], sensors) for b in range(B)])
    try:
        for s in range(S):
            mine = np.flatnonzero(sensors == s)
            gps[s].add(pos[:, mine], z[:, mine], np.full((B, len(mine)), noise[s]))
    except NumericalError as err:
        raise NumericalError(f"step 0: {err}") from None
    for b in range(B):
        for r in range(N):
            seen[b][sensors[r]][int(pos[b, r])] = z[b, r]
    latent = latent_now()
    paths[0], readings[0] = pos, z
    # φ̂'s mean at every cell (the MSE curve) is looked up once per step for the whole
    # batch; the decisions themselves only read variances at candidate cells.
    mse = np.empty((B, T + 1))
    mse[:, 0] = _mse_now(world, latent)

    # Who moves on the same belief: the whole team (the paper's Algorithm 1), or one robot
    # after another, each seeing the readings of those before it in the step.
    if config.team_update == "sequential":
        groups = [np.array([r]) for r in range(N)]
    else:
        groups = [np.arange(N)]
    plan = [(group, sources(group)) for group in groups]
    step_seconds = np.empty(T)
    for t in range(1, T + 1):
        try:
            tic = time.perf_counter()
            for group, src in plan:
                # Line 7 for every robot of the group, from the same belief; the objective is
                # evaluated at the candidate cells only.
                current = latent
                pos[:, group] = choose_batch(
                    planner, lambda cells, lat=current: objective(lat, cells), pos[:, group], world
                )
                for b in range(B):
                    cells_b = pos[b, group]
                    z[b, group] = sense(b, cells_b, sensors[group])  # line 8
                    if use_h:
                        pairs: list[list[tuple[float, int, float]]] = [[] for _ in range(S)]
                        seen_b = seen[b]
                        for r, c in zip(group.tolist(), cells_b.tolist(), strict=True):
                            s = int(sensors[r])
                            if config.refine:
                                # Line 9: co-located readings of other sensors (this or earlier
                                # steps).
                                for s2 in range(S):
                                    if s2 != s and c in seen_b[s2]:
                                        pairs[s].append((z[b, r], s2, seen_b[s2][c]))
                                        pairs[s2].append((seen_b[s2][c], s, z[b, r]))
                            seen_b[s][c] = z[b, r]
                        for s in range(S):
                            if pairs[s]:
                                h[b][s] = h[b][s].refine(pairs[s])
                # Lines 11–12, one block update per field for all missions.
                if use_h:
                    pseudo = [_pseudo(h, z, group, sensors, s) for s in range(S)]
                for s, (own, other) in enumerate(src):
                    if not len(own) and not len(other):
                        continue
                    cells = [pos[:, own]]
                    values = [z[:, own]]
                    noises = [np.full((B, len(own)), noise[s])]
                    if len(other):
                        pm, pv = pseudo[s]
                        cells.insert(0, pos[:, other])
                        values.insert(0, pm)
                        noises.insert(0, pv)
                    gps[s].add(
                        np.concatenate(cells, axis=1),
                        np.concatenate(values, axis=1),
                        np.concatenate(noises, axis=1),
                    )
                latent = latent_now()  # line 13
            step_seconds[t - 1] = (time.perf_counter() - tic) / B
            paths[t], readings[t] = pos, z
            mse[:, t] = _mse_now(world, latent)
        except NumericalError as err:  # name the step (the experiment names the trial)
            raise NumericalError(f"step {t}: {err}") from None

    results = []
    for b in range(B):
        if not np.isfinite(mse[b]).all():
            step = int(np.flatnonzero(~np.isfinite(mse[b]))[0])
            raise NumericalError(f"the latent belief has non-finite values at step {step}")
        observations = tuple(f.observations(b) for f in gps)
        results.append(
            MissionResult(
                sensors,
                paths[:, b].copy(),
                readings[:, b].copy(),
                mse[b],
                latent.mission(b),
                config.condition,
                step_seconds.copy(),
                observations,
            )
        )
    return results


# Past this many readings per cell the n × n covariance form is the cheaper exact GP ...
_COVARIANCE_FORM_RATIO = 2.0
_COVARIANCE_FORM_BYTES = 2**30  # ... if the batch's covariances fit in this much memory
# From this many cells on, a field may be kept through inducing cells (approximate, see
# aslap.gp.sparse; the rule is in _field_gp).
_SPARSE_FROM_CELLS = 4096


def _field_gp(
    world: World, s: int, B: int, capacity: int
) -> BatchGP | BatchCovarianceGP | BatchSparseGP:
    """The GP form for field s: the whitened cross-covariance (m × n per mission) while
    the readings are few, the posterior covariance (n × n) once they outnumber twice the
    cells (O(k·n²) per update instead of O(k·m·n)): the same exact posterior either way.
    On large grids (n ≥ _SPARSE_FROM_CELLS), with many readings, the sparse inducing-cell
    form, O(k·n·u) per update with u inducing cells."""
    rows, prior_mean = world.kernel_rows[s], world.spatial[s].mean
    n = world.grid.n_cells
    if n >= _SPARSE_FROM_CELLS:
        basis = world.inducing_basis(s)
        u = len(basis.inducing)
        # It pays once the readings outnumber twice the inducing cells (O(k·n·u) against
        # O(k·m·n) on average), or when V would not fit in memory.
        if 4 * u <= n and (capacity > 2 * u or B * capacity * n * 8 > _COVARIANCE_FORM_BYTES):
            return BatchSparseGP(basis, prior_mean, B, capacity)
    if capacity > _COVARIANCE_FORM_RATIO * n and B * n * n * 8 <= _COVARIANCE_FORM_BYTES:
        return BatchCovarianceGP(rows, prior_mean, B, capacity)
    return BatchGP(rows, prior_mean, B, capacity)


def _mse_now(world: World, latent: _BatchLatent | _ListLatent) -> Array:
    """MSE of every mission's φ̂ mean at this step, shape (B,)."""
    return mse_per_row(world.latent_truth, latent.means())


def _pseudo(
    h: list[list[CorrelationModel]], z: Array, group: IntArray, sensors: IntArray, s: int
) -> tuple[Array, Array]:
    """Line 11 for field s: h_{s'}(z) of every robot of the group with another sensor s',
    for every mission: means and variances of shape (B, robots)."""
    others = group[sensors[group] != s]
    B = len(z)
    mean, var = np.empty((B, len(others))), np.empty((B, len(others)))
    for j, r in enumerate(others.tolist()):
        models = [h[b][int(sensors[r])] for b in range(B)]
        mean[:, j], var[:, j] = CorrelationModel.predict_many(models, z[:, r], s)
    return mean, var


def choose_batch(planner: Planner, score, positions: IntArray, world: World) -> IntArray:
    """Every mission's moves: the planner's batched method if it has one, else one call
    per mission. ``score`` takes candidate cells (B, M) and returns their scores."""
    batched = getattr(planner, "choose_batch", None)
    if batched is not None:
        return batched(score, positions, world.grid)
    out = np.empty_like(positions)
    for b in range(len(positions)):

        def one(cells, b=b):
            cells = np.asarray(cells)
            full = np.zeros((len(positions), cells.size), dtype=np.int64)
            full[:] = cells.reshape(-1)
            return score(full)[b].reshape(cells.shape)

        out[b] = planner.choose(one, positions[b], world.grid)
    return out

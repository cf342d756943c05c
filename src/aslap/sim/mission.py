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
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from aslap.belief.fields import DEFAULT_RULE, FormRule
from aslap.belief.team import Team, TeamBelief
from aslap.config import MissionConfig
from aslap.errors import InputError, NumericalError
from aslap.models.propagation import LatentBelief, LatentMoments
from aslap.planning.budget import Budget
from aslap.planning.goals import Goal
from aslap.planning.registry import make_planner
from aslap.sim.budgets import budgeted_move, make_budget, recovery_cells, robot_budgets
from aslap.sim.latent_samples import LatentSampling
from aslap.sim.streams import default_plan_rng
from aslap.world.metrics import (
    EXTREME_METRICS,
    LEVEL_METRICS,
    calibration,
    extreme_metrics,
    level_set_metrics,
    mse_per_row,
    reliability_counts,
)
from aslap.world.scenario import World

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The steps at which a level-set goal's reliability table of p is kept.
RELIABILITY_STEPS = (25, 50, 75, 100, 150)


def check_supported(world: World, config: MissionConfig) -> None:
    """Refuse, with a clear message, settings this engine cannot run."""
    g = world.latent_map
    if g.expectations_ is None:
        why = g.no_tables_ or "LatentMap(tabulate=False)"
        if config.propagation == "quadrature":
            raise InputError(
                f"--propagation quadrature needs g's expectation tables, and this g has none "
                f"({why}); use --propagation monte-carlo"
            )
        if make_planner(config).reads_every_cell:
            raise InputError(
                f"--planner {config.planner} reads g's expectation tables, and this g has none "
                f"({why}); use --planner paper --propagation monte-carlo"
            )


def check_team(world: World, config: MissionConfig, starts: IntArray | None = None) -> None:
    """Refuse settings the engine cannot run: see :func:`check_supported`, a level
    set's VALUE outside the survey's range of the latent, a team larger than the water
    cells, and budgets it cannot keep: a per-robot budget of a
    robot the team does not have, a recovery point off the water, or (for ``starts``
    (B, N), each mission's) a recovery cell farther than a robot's budget or horizon."""
    check_supported(world, config)
    Goal.of(config).check(world)
    S, n = world.n_sensors, world.grid.n_cells
    N = S * config.robots_per_sensor
    if N > n:
        raise InputError(
            f"{N} robots (S·N_s = {S}·{config.robots_per_sensor}) but only {n} water cells; "
            "use fewer robots per sensor or a finer grid"
        )
    if config.has_budget and starts is not None:  # the budgets, the places and the starts
        make_budget(world, config, np.asarray(starts, dtype=np.int64))
    elif config.has_budget:
        robot_budgets(config, N)
        recovery_cells(world, config, np.zeros((1, N), dtype=np.int64))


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
    coverage95, z2 : ndarrays of shape (T+1,)
        φ̂'s calibration at every step (:func:`aslap.world.metrics.calibration`): the
        fraction of water cells whose truth is inside mean ± 1.96 sd, and the mean
        standardised squared error.
    latent : LatentBelief
        φ̂ at the end of the mission.
    field_variance : ndarray of shape (S, n)
        Ẑ's posterior variance of every field at every cell at the end of the mission
        (readings and pseudo-readings alike).
    condition : str
        ``"correlation"`` or ``"independent"``.
    step_seconds : ndarray of shape (T,)
        Wall time of each team decision: the moves, the readings, the belief update and
        φ̂ where the planner reads it (at its candidates, or at every cell), not the
        scoring against the truth.
    observations : tuple of (X, y, noise) per field
        Everything each field's GP was conditioned on, in order (readings and h_s
        pseudo-observations): positions (m, 2), values (m,), noise variances (m,).
    history : dict of str to ndarray, or None
        With ``record``: the belief after every step, normalised units: ``zmean`` and
        ``zvar`` (T+1, S, n), ``mean`` and ``var`` of φ̂ (T+1, n).
    distance : ndarray of shape (T+1, N)
        Metres each robot has travelled by each step (moves between cell centres).
    budget : ndarray of shape (N,) or None
        Each robot's distance budget (inf: none); None: the mission had no budget.
    home : ndarray of shape (N,) or None
        Each robot's recovery cell (with a budget).
    ended : ndarray of shape (T+1, N) or None
        With a budget: whether each robot's mission had ended by each step (it stood on
        its recovery cell with too little left to go anywhere and back, and took no more
        readings).
    latent_samples : tuple of (step, robot, cell)
        The direct latent samples the mission took (``--latent-samples``): the step each
        began (its reading reached δ ``latent_dwell`` − 1 steps later), by whom, where.
    refits : tuple of dict
        With online kernels: every refit of a field (:meth:`~aslap.belief.online.Refit.
        to_dict`: step, field, readings, p-value, the models before and after, seconds).
    goal : dict of str to ndarray of shape (T+1,)
        A goal's metrics at every step (``--goal``; empty for the map):
        :data:`~aslap.world.metrics.LEVEL_METRICS` or
        :data:`~aslap.world.metrics.EXTREME_METRICS`.
    reliability : dict of int to ndarray of shape (bins, 3)
        A level set's reliability sums (:func:`~aslap.world.metrics.reliability_counts`)
        at each of :data:`RELIABILITY_STEPS` within the horizon.
    """

    sensors: IntArray
    paths: IntArray
    readings: Array
    mse: Array
    coverage95: Array
    z2: Array
    latent: LatentBelief
    field_variance: Array
    condition: str
    step_seconds: Array
    observations: tuple[tuple[Array, Array, Array], ...]
    history: dict[str, Array] | None = None
    distance: Array | None = None
    budget: Array | None = None
    home: IntArray | None = None
    ended: NDArray[np.bool_] | None = None
    latent_samples: tuple[tuple[int, int, int], ...] = ()
    refits: tuple[dict, ...] = ()
    goal: dict[str, Array] = field(default_factory=dict)
    reliability: dict[int, Array] = field(default_factory=dict)

    @property
    def ended_home(self) -> NDArray[np.bool_] | None:
        """With a budget: whether each robot ended on its recovery cell, (N,)."""
        return None if self.home is None else self.paths[-1] == self.home


def run_mission(
    world: World,
    config: MissionConfig,
    starts: IntArray,
    rng: np.random.Generator,
    plan_rng: np.random.Generator | None = None,
    rule: FormRule = DEFAULT_RULE,
    record: bool = False,
) -> MissionResult:
    """Run Algorithm 1 from the given start cells.

    Parameters
    ----------
    starts : ndarray of shape (N,)
        Start water cell of each robot, N = S · ``config.robots_per_sensor``.
    rng : numpy.random.Generator
        Draws sensor noise (and Monte Carlo samples, if used).
    plan_rng : numpy.random.Generator, optional
        The planner's own stream (see :func:`run_missions`).
    """
    starts = np.asarray(starts, dtype=np.int64)
    plan = None if plan_rng is None else [plan_rng]
    return run_missions(world, config, starts[None, :], [rng], plan, rule, record)[0]


@contextmanager
def _at_step(t: int):
    """Name the step in a numerical failure (the experiment names the trial)."""
    try:
        yield
    except NumericalError as err:
        raise NumericalError(f"step {t}: {err}") from None


def run_missions(
    world: World,
    config: MissionConfig,
    starts: IntArray,
    rngs: list[np.random.Generator],
    plan_rngs: list[np.random.Generator] | None = None,
    rule: FormRule = DEFAULT_RULE,
    record: bool = False,
) -> list[MissionResult]:
    """Run Algorithm 1 for B independent missions at once (one per row of ``starts``).

    Mission b draws its sensor noise from ``rngs[b]`` and its planner's randomness from
    ``plan_rngs[b]`` (default: a stream derived from ``rngs[b]``), exactly as it would
    alone, so its result does not depend on which missions it is batched with. The
    missions advance in lock-step so that every numpy call (belief updates, candidate
    scores, φ̂) covers all B of them. ``step_seconds`` of each result is the batch's step
    wall time divided by B.

    Parameters
    ----------
    starts : ndarray of shape (B, N)
    rngs, plan_rngs : lists of B numpy.random.Generator
    rule : FormRule
        Which GP form each field uses.
    record : bool
        Keep the belief after every step (:attr:`MissionResult.history`; for maps).
    """
    team = Team.of(world, config.robots_per_sensor)
    starts = _checked_starts(world, config, team, starts, rngs, plan_rngs)
    plan_rngs = plan_rngs if plan_rngs is not None else [default_plan_rng(r) for r in rngs]
    if config.online_kernels == "map" and len(starts) > 1:  # each mission its own fields
        out = []
        for b in range(len(starts)):
            one = starts[b : b + 1]
            out += run_missions(world, config, one, [rngs[b]], [plan_rngs[b]], rule, record)
        return out
    planner = make_planner(config)
    belief = TeamBelief(world, team, config, len(starts), rngs, rule)
    sense = _Sensing(world, team, config, rngs)
    track = _Track(world, team, config.horizon, len(starts), record, Goal.of(config))
    everyone = np.arange(team.n_robots, dtype=np.int64)
    groups = _groups(everyone, config.team_update)

    budget = make_budget(world, config, starts)
    latent = LatentSampling(world, config, team, rngs)
    pos = starts.copy()
    z = sense(everyone, pos)  # line 2
    with _at_step(0):
        belief.observe(everyone, pos, z, first=True)  # lines 3–4
        track.score(0, belief)
    track.moved(0, pos, z, budget)
    for t in range(1, config.horizon + 1):
        if budget is not None and track.ended[t - 1].all():
            track.still(t)  # every robot of every mission is home for good
            continue
        with _at_step(t):
            tic = time.perf_counter()
            latent.start(t, pos, belief, plan_rngs)  # direct latent samples begun now
            held = latent.held()
            for group in groups:
                if budget is None:
                    moved = planner.plan(belief, team, pos, world.grid, plan_rngs, group)  # 7
                    pos = latent.steer(pos, moved, group) if latent.active else moved
                    z[:, group] = sense(group, pos[:, group])  # line 8
                    present = ~held[:, group] if held.any() else None  # a dwell reads nothing
                    belief.observe(group, pos[:, group], z[:, group], present=present)  # 9–13
                else:
                    pos, z = budgeted_move(
                        planner, belief, team, world, plan_rngs, group, budget, pos, z, sense
                    )
            if budget is not None:
                budget.step_done()
            latent.finish_step(t, belief)
            belief = belief.refitted(t)  # online kernels: the refits due after this step
            team = belief.team
            if planner.reads_every_cell:  # φ̂ everywhere, for the next decision: its cost
                belief.latent().everywhere()
            track.step_seconds[t - 1] = (time.perf_counter() - tic) / len(starts)
            track.moved(t, pos, z, budget)
            track.score(t, belief)
    track.check_finite()
    return track.results(team, belief, config.condition, budget, latent.taken)


def _taken(obs: tuple[Array, Array, Array]) -> tuple[Array, Array, Array]:
    """A field's observations without the readings nobody took (infinite noise)."""
    X, y, noise = obs
    keep = np.isfinite(noise)
    return (X, y, noise) if keep.all() else (X[keep], y[keep], noise[keep])


def _checked_starts(
    world: World,
    config: MissionConfig,
    team: Team,
    starts: IntArray,
    rngs: list[np.random.Generator],
    plan_rngs: list[np.random.Generator] | None,
) -> IntArray:
    """``starts`` as int64 (B, N), refused with a clear message if unusable (and the
    settings, :func:`check_team`)."""
    N = team.n_robots
    starts = np.asarray(starts, dtype=np.int64)
    if starts.ndim != 2 or starts.shape[1] != N:
        raise ValueError(f"starts must have shape ({N},) (S·N_s robots), got {starts.shape[1:]}")
    B, n = len(starts), world.grid.n_cells
    if len(rngs) != B or (plan_rngs is not None and len(plan_rngs) != B):
        raise ValueError(f"need one generator per mission: {B} missions, {len(rngs)} generators")
    check_team(world, config)
    if (starts < 0).any() or (starts >= n).any():
        raise ValueError(f"start cells must be water-cell indices in 0..{n - 1}")
    return starts


def _groups(everyone: IntArray, team_update: str) -> list[IntArray]:
    """Who moves on the same belief: the whole team (the paper's Algorithm 1), or one
    robot after another, each seeing the readings of those before it in the step."""
    if team_update == "sequential":
        return [everyone[r : r + 1] for r in range(len(everyone))]
    return [everyone]


class _Sensing:
    """Line 8: each mission's noisy readings, from its own noise stream."""

    def __init__(self, world: World, team: Team, config: MissionConfig, rngs):
        self.truth, self.sensors, self.rngs = world.truth, team.sensors, rngs
        self.noise_sd = np.sqrt(team.noise) if config.sensor_noise else np.zeros(team.n_sensors)

    def __call__(self, robots: IntArray, cells: IntArray) -> Array:
        """Readings of the robots (k,) at cells (B, k): (B, k)."""
        kinds = self.sensors[robots]
        return np.stack(
            [
                self.truth[cells[b], kinds]
                + self.noise_sd[kinds] * self.rngs[b].standard_normal(len(kinds))
                for b in range(len(self.rngs))
            ]
        )


class _Track:
    """What the missions did (paths, readings, step times) and how well φ̂ matched the
    truth at every step (MSE, calibration; the belief itself with ``record``)."""

    def __init__(
        self, world: World, team: Team, T: int, B: int, record: bool, goal: Goal | None = None
    ):
        S, N, n = team.n_sensors, team.n_robots, world.grid.n_cells
        self.world = world
        self.goal = goal if goal is not None and not goal.is_map else None
        level = self.goal is not None and self.goal.is_level
        self.goal_names = LEVEL_METRICS if level else () if self.goal is None else EXTREME_METRICS
        self.goal_scores = np.empty((len(self.goal_names), B, T + 1))
        self.reliability: dict[int, Array] = {}
        self.kept = [t for t in RELIABILITY_STEPS if level and t <= T]  # reliability's steps
        if level:  # the true event at every cell: a level set's τ is the same at every step
            tau, truth = self.goal.level(world), world.latent_truth
            self.event = truth > tau if self.goal.upper else truth < tau
        self.paths = np.empty((T + 1, B, N), dtype=np.int64)
        self.readings = np.empty((T + 1, B, N))
        self.scores = np.empty((3, B, T + 1))  # MSE, coverage95, z2
        self.hist = (
            {
                "zmean": np.empty((T + 1, B, S, n)),
                "zvar": np.empty((T + 1, B, S, n)),
                "mean": np.empty((T + 1, B, n)),
                "var": np.empty((T + 1, B, n)),
            }
            if record
            else None
        )
        self.step_seconds = np.empty(T)
        self.distance = np.zeros((T + 1, B, N))
        self.ended = np.zeros((T + 1, B, N), dtype=bool)

    def moved(self, t: int, pos: IntArray, z: Array, budget: Budget | None) -> None:
        self.paths[t], self.readings[t] = pos, z
        if t:
            before = self.paths[t - 1]
            self.distance[t] = self.distance[t - 1] + self.world.grid.move_metres(before, pos)
        if budget is not None:
            self.ended[t] = budget.ended(pos)

    def still(self, t: int) -> None:
        """Step t with nobody moving or reading: everything as at t − 1."""
        for a in (self.paths, self.readings, self.distance, self.ended):
            a[t] = a[t - 1]
        self.scores[:, :, t] = self.scores[:, :, t - 1]
        self.goal_scores[:, :, t] = self.goal_scores[:, :, t - 1]
        if t in self.kept:  # the belief of step t − 1, unchanged
            self.reliability[t] = reliability_counts(self.event, self._last_p)
        self.step_seconds[t - 1] = 0.0
        if self.hist is not None:
            for v in self.hist.values():
                v[t] = v[t - 1]

    def score(self, t: int, belief: TeamBelief) -> None:
        """φ̂ at every cell (the MSE and calibration curves), one lookup for the whole
        batch; the decisions themselves only read φ̂ where the planner asks."""
        now = belief.mapped()
        truth = self.world.latent_truth
        self.scores[0, :, t] = mse_per_row(truth, now.mean)
        self.scores[1:, :, t] = calibration(truth, now.mean, now.var)
        if self.goal is not None:
            self._score_goal(t, now.mean, now.var)
        if self.hist is not None:
            self.hist["zmean"][t], self.hist["zvar"][t] = belief.zmean(), belief.zvar()
            self.hist["mean"][t], self.hist["var"][t] = now.mean, now.var

    def _score_goal(self, t: int, mean: Array, var: Array) -> None:
        """The goal's metrics at step t (and, for a level set, its reliability sums)."""
        goal, world = self.goal, self.world
        if goal.is_extreme:
            scores = extreme_metrics(world.grid.centres, world.latent_truth, mean, goal.upper)
            scores[1] *= world.scalers[world.latent].span  # the regret in the latent's units
            self.goal_scores[:, :, t] = scores
            return
        p = goal.probability(world, mean, var)
        self.goal_scores[:, :, t] = level_set_metrics(self.event, p)
        self._last_p = p  # for the steps nobody moves (still)
        if t in self.kept:
            self.reliability[t] = reliability_counts(self.event, p)

    def check_finite(self) -> None:
        for b in range(self.scores.shape[1]):
            if not np.isfinite(self.scores[:, b]).all():
                step = int(np.flatnonzero(~np.isfinite(self.scores[:, b]).all(axis=0))[0])
                raise NumericalError(f"the latent belief has non-finite values at step {step}")

    def results(
        self,
        team: Team,
        belief: TeamBelief,
        condition: str,
        budget: Budget | None = None,
        taken: list[list[tuple[int, int, int]]] | None = None,
    ) -> list[MissionResult]:
        """One :class:`MissionResult` per mission (copies: independent of the batch)."""
        latent = belief.latent()
        mapped = belief.mapped() if belief.discrepancy is not None else None
        zvar = belief.zvar()
        hist = self.hist
        with_budget = budget is not None
        return [
            MissionResult(
                team.sensors,
                self.paths[:, b].copy(),
                self.readings[:, b].copy(),
                self.scores[0, b].copy(),
                self.scores[1, b].copy(),
                self.scores[2, b].copy(),
                latent.mission(b)
                if mapped is None
                else LatentMoments(
                    mapped.mean[b].copy(), mapped.var[b].copy(), mapped.epistemic[b].copy()
                ),
                zvar[b].copy(),
                condition,
                self.step_seconds.copy(),
                tuple(_taken(f.observations(b)) for f in belief.fields),
                None if hist is None else {k: v[:, b].copy() for k, v in hist.items()},
                self.distance[:, b].copy(),
                budget.total[b].copy() if with_budget else None,
                budget.home[b].copy() if with_budget else None,
                self.ended[:, b].copy() if with_budget else None,
                tuple(taken[b]) if taken else (),
                tuple(r.to_dict() for r in belief.online.refits) if belief.online else (),
                {k: self.goal_scores[i, b].copy() for i, k in enumerate(self.goal_names)},
                {t: r[b].copy() for t, r in self.reliability.items()},
            )
            for b in range(self.scores.shape[1])
        ]

"""Direct latent samples in a mission: who takes the K of them, when and where, and the
dwell each costs (``--latent-samples K``, ``--latent-dwell D``, ``--latent-rule``).

A latent sample holds its robot D steps in its cell, taking no observable reading (an
ORP probe settling, a water sample drawn); its reading, the truth there plus the noise
of the survey's latent column, reaches δ when the dwell ends
(:meth:`~aslap.belief.team.TeamBelief.observe_latent`).

Rules (docs/decisions.md, "Direct latent samples"):

* ``plan``: the samples are handed out at a pace: δ's hyperparameters are only learned
  from latent readings, so the samples must not all wait for the end. Sample j (of K)
  is handed out from step d_{j−1} (d_0 = 1) and is due by d_j = ⌈j (T − D + 1) / K⌉.
  At its hand-out the planner picks the water cell where one more reading lowers δ's
  variance summed over the lake most (every sample costs the same dwell), and the free
  robot nearest it goes there by a shortest water path, reading its sensor on the way.
  Between hand-outs a free robot samples where it stands when its cell is a good spot,
  L at least 90 % of the lake's best, and worth more than what it gives up: with L the
  fall of δ's variance per step of dwell and G the robot's best one-step gain of
  observable readings (:class:`~aslap.planning.infogain.InfoGainPlanner`'s score, the
  same units: φ̂'s variance summed over the lake), L ≥ G.
* ``random``: K water cells drawn uniformly before the mission; ``spread``: K cells
  filling the water (greedy farthest-point design from the cell nearest the middle).
  At the same pace, cell j goes at d_{j−1} to the free robot nearest it.

A robot sent to a cell samples on arrival, or where it is at the last step that leaves
it its dwell.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from aslap.belief.team import Team, TeamBelief
from aslap.config import MissionConfig
from aslap.planning.infogain import InfoGainPlanner
from aslap.planning.ties import argmax_tied
from aslap.sim.streams import latent_rng
from aslap.world.scenario import World

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

GOOD_SPOT = 0.9  # a robot samples where it stands only where L is this near the lake's best


def spread_cells(centres: Array, k: int) -> IntArray:
    """k water cells filling the water: the cell nearest the centroid, then each time
    the cell farthest from those chosen (straight-line distance; the first of equals)."""
    if k == 0:
        return np.zeros(0, dtype=np.int64)
    mid = centres.mean(axis=0)
    chosen = [int(np.argmin(((centres - mid) ** 2).sum(axis=1)))]
    near = ((centres - centres[chosen[0]]) ** 2).sum(axis=1)
    for _ in range(k - 1):
        c = int(np.argmax(near))
        chosen.append(c)
        near = np.minimum(near, ((centres - centres[c]) ** 2).sum(axis=1))
    return np.asarray(chosen, dtype=np.int64)


def due_steps(k: int, horizon: int, dwell: int) -> IntArray:
    """d_1..d_K, the step by which each sample must have started (its reading then
    arrives by the horizon); d_0 = 1 first."""
    last = max(1, horizon - dwell + 1)
    return np.array([math.ceil(j * last / k) for j in range(1, k + 1)], dtype=np.int64)


class LatentSampling:
    """The latent samples of B missions: the robots held, the readings on their way.

    Parameters
    ----------
    world, config, team : the mission's.
    rngs : list of numpy.random.Generator
        The missions' noise generators; the samples draw from a stream derived from each
        (:func:`~aslap.sim.streams.latent_rng`), so observable noise is as without them.
    """

    def __init__(
        self, world: World, config: MissionConfig, team: Team, rngs: list[np.random.Generator]
    ):
        B, N = len(rngs), team.n_robots
        self.world, self.config = world, config
        self.K, self.dwell, self.rule = (
            config.latent_samples,
            config.latent_dwell,
            config.latent_rule,
        )
        self.rngs = [latent_rng(r) for r in rngs]
        self.noise_sd = math.sqrt(world.latent_spatial.noise) if config.sensor_noise else 0.0
        self.due = due_steps(self.K, config.horizon, self.dwell) if self.K else np.zeros(0, int)
        self.started = np.zeros(B, dtype=np.int64)  # samples begun per mission
        self.hold = np.zeros((B, N), dtype=np.int64)  # steps each robot still stays
        self.target = np.full((B, N), -1, dtype=np.int64)  # a naive rule's cell per robot
        self.pending: list[tuple[int, int, int, int]] = []  # (mission, robot, cell, step)
        self.taken: list[list[tuple[int, int, int]]] = [[] for _ in range(B)]  # (step, r, c)
        n = world.grid.n_cells
        if self.rule == "random":
            self.cells = [g.choice(n, self.K, replace=False) for g in self.rngs]
        elif self.rule == "spread":
            self.cells = [spread_cells(world.grid.centres, self.K)] * B
        else:
            self.cells = []
        self._gain = InfoGainPlanner(coordinate=False)

    @property
    def active(self) -> bool:
        return self.K > 0

    def held(self) -> NDArray[np.bool_]:
        """Robots that stay in their cell this step (B, N)."""
        return self.hold > 0

    def start(
        self, t: int, pos: IntArray, belief: TeamBelief, plan_rngs: list[np.random.Generator]
    ) -> None:
        """Step t, before the moves: begin the samples this step's rule calls for."""
        if not self.active:
            return
        if self.rule == "plan":
            self._plan(t, pos, belief, plan_rngs)
        else:
            self._naive(t, pos)

    def _free(self) -> NDArray[np.bool_]:
        return (self.hold == 0) & (self.target < 0)

    def _begin(self, t: int, b: int, r: int, cell: int) -> None:
        self.hold[b, r] = self.dwell
        self.target[b, r] = -1
        self.started[b] += 1
        self.pending.append((b, r, cell, t + self.dwell - 1))
        self.taken[b].append((t, r, cell))

    def _plan(
        self, t: int, pos: IntArray, belief: TeamBelief, plan_rngs: list[np.random.Generator]
    ) -> None:
        """A robot whose spot is good and worth more than its observable readings
        samples there; otherwise the next cell is handed out at the pace."""
        if t > self.config.horizon - self.dwell + 1:
            return
        g = belief.latent().everywhere()
        d = belief.discrepancy
        gain = None
        free = self._free()
        for b in np.flatnonzero((self.started < self.K) & free.any(axis=1)).tolist():
            if self._handed(b) >= self.K:
                continue
            robots = np.flatnonzero(free[b])
            L = d.value(b, pos[b, robots], g) / self.dwell
            if L.max() < GOOD_SPOT * d.best_value(b, g) / self.dwell:
                continue
            if gain is None:  # every mission's observable gains, on the live belief
                gain = self._gain.scores(belief, belief.team, pos, self.world.grid).max(axis=2)
            worth = L >= gain[b, robots]
            if worth.any():
                pick = int(argmax_tied(np.where(worth, L, -np.inf)[None, :], [plan_rngs[b]])[0])
                self._begin(t, b, int(robots[pick]), int(pos[b, robots[pick]]))
        self._hand_out(t, pos, lambda b, robots: self._best_cell(b, robots, pos, belief, g))

    def _best_cell(
        self, b: int, robots: IntArray, pos: IntArray, belief: TeamBelief, g
    ) -> tuple[int, int]:
        """The plan rule's next cell and who goes: the water cell with the largest fall
        of δ's variance (every sample costs the same dwell; the robot keeps reading its
        sensor on the way there), and the free robot nearest it (the first of equals)."""
        every = np.arange(self.world.grid.n_cells, dtype=np.int64)
        c = int(np.argmax(belief.discrepancy.value(b, every, g)))
        moves = self.world.grid.distances_from(np.array([c]))[0, pos[b, robots]]
        return int(robots[int(np.argmin(moves))]), c

    def _handed(self, b: int) -> int:
        """Samples begun or on their way in mission b."""
        return int(self.started[b] + (self.target[b] >= 0).sum())

    def _naive(self, t: int, pos: IntArray) -> None:
        grid = self.world.grid

        def nearest(b: int, robots: IntArray) -> tuple[int, int]:
            cell = int(self.cells[b][self._handed(b)])
            far = grid.distances_from(np.array([cell]))[0, pos[b, robots]]
            return int(robots[int(np.argmin(far))]), cell

        self._hand_out(t, pos, nearest)

    def _hand_out(self, t: int, pos: IntArray, choose) -> None:
        """Robots that reached their cell, or whose time is up, sample where they are;
        at the pace (sample j from step d_{j−1}) the next cell goes to a free robot,
        ``choose(b, free robots)`` → (robot, cell)."""
        last = self.config.horizon - self.dwell + 1
        for b in range(len(self.started)):
            for r in np.flatnonzero(self.target[b] >= 0).tolist():
                if pos[b, r] == self.target[b, r] or t >= last:
                    self._begin(t, b, r, int(pos[b, r]))
            j = self._handed(b)
            if j >= self.K or t > last or t < (1 if j == 0 else int(self.due[j - 1])):
                continue
            free = np.flatnonzero(self._free()[b])
            if not len(free):
                continue
            r, cell = choose(b, free)
            if pos[b, r] == cell:
                self._begin(t, b, r, cell)
            else:
                self.target[b, r] = cell

    def steer(self, pos: IntArray, planned: IntArray, robots: IntArray) -> IntArray:
        """The moves of ``robots`` (k,) the planner chose, ``planned`` (B, N), with the
        held robots kept in place and those sent to a cell on their way there: the
        water neighbour nearest it (the first of equals)."""
        out = planned.copy()
        held = self.held()
        out[:, robots] = np.where(held[:, robots], pos[:, robots], planned[:, robots])
        grid = self.world.grid
        for b, r in zip(*np.nonzero(self.target >= 0), strict=True):
            if r not in robots or held[b, r]:
                continue
            nb = grid.neighbours[pos[b, r]]
            nb = nb[nb >= 0]
            dist = grid.distances_from(np.array([self.target[b, r]]))[0, nb]
            out[b, r] = nb[int(np.argmin(dist))]
        return out

    def finish_step(self, t: int, belief: TeamBelief) -> None:
        """End of step t: the dwells tick; readings whose dwell ends reach δ."""
        self.hold = np.maximum(self.hold - 1, 0)
        done = [p for p in self.pending if p[3] <= t]
        if not done:
            return
        self.pending = [p for p in self.pending if p[3] > t]
        truth = self.world.latent_truth
        missions = np.array([p[0] for p in done], dtype=np.int64)
        cells = np.array([p[2] for p in done], dtype=np.int64)
        values = truth[cells] + np.array(
            [self.noise_sd * self.rngs[b].standard_normal() for b in missions.tolist()]
        )
        belief.observe_latent(missions, cells, values)

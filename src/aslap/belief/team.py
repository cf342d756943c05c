"""The team and its belief: who carries which sensor, and Ẑ, h_s and φ̂ for B missions.

:class:`TeamBelief` is the state of Algorithm 1 between moves: one
:class:`~aslap.belief.fields.FieldPosterior` per observable field (Ẑ), each mission's
correlation models h_s and its record of co-located readings (for refine), and φ̂ = g(Ẑ)
read where it is needed. :meth:`TeamBelief.observe` is lines 9–12 of Algorithm 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from aslap.belief.fields import DEFAULT_RULE, FieldPosterior, FormRule, field_posterior
from aslap.belief.latent import MonteCarloLatent, TabulatedLatent, tabulated_moments
from aslap.config import MissionConfig
from aslap.models.correlation import CorrelationModel
from aslap.models.propagation import LatentMoments, monte_carlo
from aslap.world.scenario import World

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Team:
    """N robots, each carrying one of S sensor types.

    Attributes
    ----------
    sensors : ndarray of shape (N,)
        Sensor type of each robot: robots 0..N_s−1 carry sensor 0, the next N_s sensor 1,
        and so on (the paper's footnote: N_s robots per type).
    noise : ndarray of shape (S,)
        Each sensor's reading-noise variance (normalised units²).
    names : tuple of str
        The S observables, in sensor order.
    """

    sensors: IntArray
    noise: Array
    names: tuple[str, ...]

    @classmethod
    def of(cls, world: World, robots_per_sensor: int) -> Team:
        S = world.n_sensors
        sensors = np.repeat(np.arange(S, dtype=np.int64), robots_per_sensor)
        return cls(sensors, np.array([m.noise for m in world.spatial]), world.observables)

    @property
    def n_robots(self) -> int:
        """N."""
        return len(self.sensors)

    @property
    def n_sensors(self) -> int:
        """S."""
        return len(self.noise)


class TeamBelief:
    """Ẑ, h_s and φ̂ of B missions of one team on one world.

    Parameters
    ----------
    world : World
    team : Team
    config : MissionConfig
        Horizon (sets each field's capacity), condition (h_s or not), refine and the
        propagation.
    batch : int
        B.
    rngs : list of numpy.random.Generator, optional
        One per mission; only Monte Carlo propagation draws from them.
    rule : FormRule
        Which GP form each field uses.
    """

    def __init__(
        self,
        world: World,
        team: Team,
        config: MissionConfig,
        batch: int,
        rngs: list[np.random.Generator] | None = None,
        rule: FormRule = DEFAULT_RULE,
    ):
        self.world, self.team, self.config = world, team, config
        self.batch = batch
        self.rngs = rngs
        S = team.n_sensors
        self.use_h = config.correlation and S > 1
        self.h = [list(world.correlations) for _ in range(batch)]
        # Per mission and sensor: the latest real reading in each cell (for refine).
        self._seen: list[list[dict[int, float]]] = [[{} for _ in range(S)] for _ in range(batch)]
        sensors = team.sensors
        # A field takes its robots' first readings, then at every step its robots'
        # readings and (with h_s) one pseudo-observation per robot of another sensor.
        capacity = [
            int((sensors == s).sum())
            + config.horizon * (int((sensors == s).sum()) + self.use_h * int((sensors != s).sum()))
            for s in range(S)
        ]
        self.fields: list[FieldPosterior] = [
            field_posterior(world, s, batch, capacity[s], rule) for s in range(S)
        ]
        self._latent: TabulatedLatent | MonteCarloLatent | None = None

    # ------------------------------------------------------------------ reading it
    def zmean(self) -> Array:
        """Ẑ's means, shape (B, S, n)."""
        return np.stack([f.mean for f in self.fields], axis=1)

    def zsd(self) -> Array:
        """Ẑ's standard deviations, shape (B, S, n)."""
        return np.sqrt(np.stack([f.var for f in self.fields], axis=1))

    def marginals(self, cells: IntArray) -> tuple[Array, Array]:
        """Ẑ's means and standard deviations at cells (B, M): each (B, S, M)."""
        B, M = cells.shape
        bi = np.arange(B)[:, None]
        mean = np.stack([f.mean[bi, cells] for f in self.fields], axis=1)
        sd = np.sqrt(np.stack([f.var[bi, cells] for f in self.fields], axis=1))
        return mean, sd

    def latent(self) -> TabulatedLatent | MonteCarloLatent:
        """φ̂ now (computed once per belief state; Monte Carlo draws then)."""
        if self._latent is None:
            self._latent = self._propagate()
        return self._latent

    def latent_given(self, cells: IntArray, zmean: Array, zsd: Array) -> LatentMoments:
        """φ̂ at cells (B, M) if Ẑ there had means ``zmean`` and standard deviations
        ``zsd`` (B, S, M): a what-if that leaves this belief untouched. Deterministic
        (the tables), whatever the mission's propagation."""
        B, M = cells.shape
        S = zmean.shape[1]
        mu = zmean.transpose(1, 0, 2).reshape(S, B * M)
        sd = zsd.transpose(1, 0, 2).reshape(S, B * M)
        out = tabulated_moments(self.world.latent_map, mu, sd)
        return LatentMoments(
            out.mean.reshape(B, M), out.var.reshape(B, M), out.epistemic.reshape(B, M)
        )

    def _propagate(self) -> TabulatedLatent | MonteCarloLatent:
        g = self.world.latent_map
        zmean, zsd = self.zmean(), self.zsd()
        if self.config.propagation == "quadrature":
            return TabulatedLatent(g, zmean, zsd)
        if self.rngs is None:
            raise ValueError("Monte Carlo propagation needs one numpy.random.Generator per mission")
        c = self.config
        parts = [
            monte_carlo(zmean[b].T, zsd[b].T ** 2, g.predict_fast, c.mc_samples, self.rngs[b])
            for b in range(self.batch)
        ]
        return MonteCarloLatent(parts)

    # ------------------------------------------------------------------ conditioning it
    def observe(self, robots: IntArray, cells: IntArray, readings: Array, first: bool = False):
        """Condition on the readings (B, k) of ``robots`` (k,) at ``cells`` (B, k).

        Algorithm 1, lines 9–12 (``first``: line 3, the first readings, without h_s):
        refine each mission's h_s with co-located readings, turn every reading of sensor
        s into pseudo-observations of the other fields (condition ``correlation``), and
        condition each field on its robots' readings and its pseudo-observations, one
        block update per field for all missions.
        """
        robots = np.asarray(robots, dtype=np.int64)
        sensors, noise = self.team.sensors, self.team.noise
        kinds = sensors[robots]
        use_h = self.use_h and not first
        if use_h:
            self._refine(kinds, cells, readings)
        pseudo = (
            [self._pseudo(robots, readings, s) for s in range(self.team.n_sensors)]
            if use_h
            else None
        )
        B = self.batch
        for s, field in enumerate(self.fields):
            own = np.flatnonzero(kinds == s)
            other = np.flatnonzero(kinds != s) if use_h else own[:0]
            if not len(own) and not len(other):
                continue
            parts_c, parts_y, parts_n = (
                [cells[:, own]],
                [readings[:, own]],
                [np.full((B, len(own)), noise[s])],
            )
            if len(other):
                pm, pv = pseudo[s]
                parts_c.insert(0, cells[:, other])
                parts_y.insert(0, pm)
                parts_n.insert(0, pv)
            field.add(
                np.concatenate(parts_c, axis=1),
                np.concatenate(parts_y, axis=1),
                np.concatenate(parts_n, axis=1),
            )
        if first:
            for b in range(B):
                for j, r in enumerate(robots.tolist()):
                    self._seen[b][sensors[r]][int(cells[b, j])] = readings[b, j]
        self._latent = None

    def _refine(self, kinds: IntArray, cells: IntArray, readings: Array) -> None:
        """Line 9: pair each reading with the latest reading of every other sensor in
        the same cell (this or an earlier step) and refine both sensors' h."""
        S = self.team.n_sensors
        for b in range(self.batch):
            pairs: list[list[tuple[float, int, float]]] = [[] for _ in range(S)]
            seen = self._seen[b]
            for s, c, z in zip(
                kinds.tolist(), cells[b].tolist(), readings[b].tolist(), strict=True
            ):
                if self.config.refine:
                    for s2 in range(S):
                        if s2 != s and c in seen[s2]:
                            pairs[s].append((z, s2, seen[s2][c]))
                            pairs[s2].append((seen[s2][c], s, z))
                seen[s][c] = z
            for s in range(S):
                if pairs[s]:
                    self.h[b][s] = self.h[b][s].refine(pairs[s])

    def _pseudo(self, robots: IntArray, readings: Array, s: int) -> tuple[Array, Array]:
        """Line 11 for field s: h_{s'}(z) of every robot of another sensor s', for every
        mission: means and variances of shape (B, robots)."""
        kinds = self.team.sensors[robots]
        others = np.flatnonzero(kinds != s)
        B = self.batch
        mean, var = np.empty((B, len(others))), np.empty((B, len(others)))
        for j, i in enumerate(others.tolist()):
            models = [self.h[b][int(kinds[i])] for b in range(B)]
            mean[:, j], var[:, j] = CorrelationModel.predict_many(models, readings[:, i], s)
        return mean, var

"""The team and its belief: who carries which sensor, and Ẑ, h_s and φ̂ for B missions.

:class:`TeamBelief` is the state of Algorithm 1 between moves: one
:class:`~aslap.belief.fields.FieldPosterior` per observable field (Ẑ), each mission's
correlation models h_s and its record of co-located readings (for refine), and φ̂ = g(Ẑ)
read where it is needed. :meth:`TeamBelief.observe` is lines 9–12 of Algorithm 1.

Pseudo-readings (line 11) and where their error belongs (docs/decisions.md): a reading z_s
of sensor s at cell c becomes, for every other field t, a pseudo-reading of t at c with
value m_h(z_s) and error variance τ² = v_h(z_s) (h_s's prediction). With
``pseudo_errors="place"`` (the default) the error is τ·(√ρ u_st(c) + √(1 − ρ) ε): u_st a
unit-variance residual field shared by every pseudo-reading of t from sensor s (a block
of t's state, so revisits and neighbouring cells share it), ε independent per reading;
ρ and u_st's length scale are learned from the history
(:class:`~aslap.models.correlation.ResidualModel`). ``pseudo_errors="visit"`` treats each
pseudo-reading's error as independent (the paper's Algorithm 1 read literally), which
makes the belief overconfident when places are revisited.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from aslap.belief.discrepancy import Discrepancy
from aslap.belief.fields import (
    DEFAULT_RULE,
    FieldPosterior,
    FormRule,
    field_posterior,
    form_of,
    make_form,
    settle,
)
from aslap.belief.latent import MonteCarloLatent, TabulatedLatent, tabulated_moments
from aslap.belief.online import OnlineKernels
from aslap.config import MissionConfig
from aslap.gp.sites import Sites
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


@dataclass(frozen=True)
class FieldObservations:
    """What k readings (B, k) tell one field: a site, a value and a noise variance per
    reading, and which readings concern the field at all (its own sensor's, and with
    h_s the other sensors' as pseudo-readings).

    Attributes
    ----------
    sites : Sites
    values : ndarray of shape (B, k)
    noise : ndarray of shape (B, k)
    active : ndarray of bool, shape (B, k)
    """

    sites: Sites
    values: Array
    noise: Array
    active: NDArray[np.bool_]


class TeamBelief:
    """Ẑ, h_s and φ̂ of B missions of one team on one world.

    Parameters
    ----------
    world : World
    team : Team
    config : MissionConfig
        Horizon (sets each field's capacity), condition (h_s or not), refine, the
        pseudo-readings' error model and the propagation.
    batch : int
        B.
    rngs : list of numpy.random.Generator, optional
        One per mission; only Monte Carlo propagation draws from them.
    rule : FormRule
        Which GP form each field uses.
    settle_forms : bool
        Let each field change form as its observations grow (:func:`~aslap.belief.
        fields.settle`; a field session, whose length is unknown), instead of keeping
        the form the horizon picked (a simulation: its results stay as they were).
    """

    def __init__(
        self,
        world: World,
        team: Team,
        config: MissionConfig,
        batch: int,
        rngs: list[np.random.Generator] | None = None,
        rule: FormRule = DEFAULT_RULE,
        settle_forms: bool = False,
    ):
        self.world, self.team, self.config = world, team, config
        self.batch = batch
        self.rule, self.settle_forms = rule, settle_forms
        self.rngs = rngs
        S = team.n_sensors
        self.use_h = config.correlation and S > 1
        place = self.use_h and config.pseudo_errors == "place"
        # Field t's residual blocks: one per other sensor (block j + 1 for sources[t][j]).
        self.sources = [tuple(s for s in range(S) if s != t) if place else () for t in range(S)]
        self.h = [list(world.correlations) for _ in range(batch)]
        # Per mission, for each ordered pair of sensors (s, s2): s's readings by cell not
        # yet paired with a reading of s2 (refine uses every co-located pair once).
        self._unpaired: list[dict[tuple[int, int], dict[int, float]]] = [
            {(s, s2): {} for s in range(S) for s2 in range(S) if s != s2} for _ in range(batch)
        ]
        sensors = team.sensors
        # A field takes its robots' first readings, then at every step its robots'
        # readings and (with h_s) at most one pseudo-reading per robot of another sensor.
        capacity = [
            int((sensors == s).sum())
            + config.horizon * (int((sensors == s).sum()) + self.use_h * int((sensors != s).sum()))
            for s in range(S)
        ]
        self.fields: list[FieldPosterior] = [
            field_posterior(world, s, batch, capacity[s], rule, self.sources[s]) for s in range(S)
        ]
        self._latent: TabulatedLatent | MonteCarloLatent | None = None
        # g's error δ (config.discrepancy "survey"): corrected by direct latent readings.
        self.discrepancy = (
            Discrepancy(
                world.grid.centres,
                world.discrepancy_prior(),
                world.latent_spatial.noise,
                batch,
                world.latent_map.noise,
            )
            if config.discrepancy == "survey"
            else None
        )
        self._mapped: LatentMoments | None = None
        # With online kernels (one mission at a time): the refits, and every field
        # update (:meth:`rebuilt` replays them).
        self.online: OnlineKernels | None = None
        self.history: list[list[tuple]] | None = None
        if config.online_kernels == "map":
            if batch != 1:
                raise ValueError("online kernels refit one mission's fields: batch must be 1")
            self.online = OnlineKernels(world.spatial, world.grid.centres)
            self.history = [[] for _ in range(S)]

    def refitted(self, step: int) -> TeamBelief:
        """With online kernels: the belief after the refits due now (this one if none is
        due), each logged in ``online.refits``."""
        if self.online is None:
            return self
        due = self.online.due()
        if not due:
            return self
        models = list(self.world.spatial)
        for t in due:
            models[t] = self.online.refit(t, step)
        tic = time.perf_counter()
        out = self.rebuilt(self.world.with_spatial(tuple(models)))
        self.online.done(time.perf_counter() - tic)
        return out

    def rebuilt(self, world: World) -> TeamBelief:
        """This belief under another world's field models (online kernels): a belief
        built on ``world`` that takes every field update this one took, in order, the
        fields' own readings with the new models' noise (the pseudo-readings as they
        were: h_s made them); h_s, the co-located readings and δ carried over."""
        if self.history is None:
            raise ValueError("rebuilt needs a belief that keeps its history (online kernels)")
        team = Team(self.team.sensors, np.array([m.noise for m in world.spatial]), self.team.names)
        out = TeamBelief(
            world,
            team,
            self.config,
            self.batch,
            self.rngs,
            self.rule,
            self.settle_forms,
        )
        noise = out.team.noise
        for t, updates in enumerate(self.history):
            for sites, values, var, own, per in updates:
                var = np.where(own & np.isfinite(var), noise[t] / per, var)
                out.fields[t].add(sites, values, var)
                if out.settle_forms:
                    out.fields[t] = settle(out.fields[t], out.rule)
            out.history[t] = list(updates)
        out.h, out._unpaired, out.discrepancy = self.h, self._unpaired, self.discrepancy
        out.online = self.online
        return out

    # ------------------------------------------------------------------ reading it
    def zmean(self) -> Array:
        """Ẑ's means, shape (B, S, n)."""
        return np.stack([f.mean for f in self.fields], axis=1)

    def zvar(self) -> Array:
        """Ẑ's variances, shape (B, S, n)."""
        return np.stack([f.var for f in self.fields], axis=1)

    def zsd(self) -> Array:
        """Ẑ's standard deviations, shape (B, S, n)."""
        return np.sqrt(self.zvar())

    def marginals(self, cells: IntArray) -> tuple[Array, Array]:
        """Ẑ's means and standard deviations at cells (B, M): each (B, S, M)."""
        bi = np.arange(len(cells))[:, None]
        mean = np.stack([f.mean[bi, cells] for f in self.fields], axis=1)
        sd = np.sqrt(np.stack([f.var[bi, cells] for f in self.fields], axis=1))
        return mean, sd

    def latent(self) -> TabulatedLatent | MonteCarloLatent:
        """φ̂ now (computed once per belief state; Monte Carlo draws then)."""
        if self._latent is None:
            self._latent = self._propagate()
        return self._latent

    def mapped(self) -> LatentMoments:
        """φ̂ at every cell of every mission (B, n) as it is scored, mapped and reported:
        :meth:`latent` everywhere, with g's error δ when the belief models it
        (:mod:`aslap.belief.discrepancy`). The planners of observable readings read
        :meth:`latent`, the part their readings can change."""
        now = self.latent().everywhere()
        if self.discrepancy is None:
            return now
        if self._mapped is None:
            self._mapped = self.discrepancy.correct(now)
        return self._mapped

    def observe_latent(self, missions: IntArray, cells: IntArray, values: Array) -> None:
        """Condition δ on direct latent readings ``values`` (normalised) at ``cells``,
        one per entry of ``missions`` (all (k,))."""
        if self.discrepancy is None:
            raise ValueError("this belief does not model g's error (discrepancy off)")
        cells = np.asarray(cells, dtype=np.int64)
        if len(cells) and (cells.min() < 0 or cells.max() >= self.world.grid.n_cells):
            raise ValueError(f"latent readings' cells must be in 0..{self.world.grid.n_cells - 1}")
        if not np.isfinite(np.asarray(values, dtype=np.float64)).all():
            raise ValueError("latent readings must be finite")
        now = self.latent().everywhere()
        for b, c, y in zip(
            np.asarray(missions).tolist(),
            np.asarray(cells).tolist(),
            np.asarray(values).tolist(),
            strict=True,
        ):
            self.discrepancy.add(b, c, y, now)
        self._mapped = None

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

    # ------------------------------------------------------------------ readings
    def expected_readings(self, kinds: IntArray, cells: IntArray) -> Array:
        """What robots of sensors ``kinds`` would read at ``cells`` (both (B, k)): the
        mean of their own field there."""
        bi = np.arange(len(cells))[:, None]
        return self.zmean()[bi, kinds, cells]

    def observations(
        self,
        kinds: IntArray,
        cells: IntArray,
        readings: Array | None,
        with_h: bool = True,
        counts: IntArray | None = None,
        present: NDArray[np.bool_] | None = None,
    ) -> list[FieldObservations]:
        """What readings of sensors ``kinds`` at ``cells`` (B, k) tell each field (lines
        11–12): their own sensor's field a reading with the sensor's noise; with h_s
        (condition ``correlation``, ``with_h``) every other field a pseudo-reading.
        ``readings`` None: the readings expected (:meth:`expected_readings`), for
        planning (only the noise and the sites then matter).

        ``counts`` (k,): each reading is the mean of that many readings of its sensor at
        its cell (default 1). Its noise is the sensor's over the count: the exact update
        for k readings with independent noise at one place. Its pseudo-reading is h_s's
        at the mean reading, with the part of its error that belongs to each visit over
        the count too (the place part stays whole); exact where h_s is linear with a
        constant variance over the readings' spread, which the sensor's noise keeps
        small.

        ``present`` (B, k): False for a robot that takes no reading (its mission has
        ended): its reading and pseudo-readings get infinite noise, which the updates
        take exactly as no observation (a zero row, the posterior unchanged)."""
        B, k = cells.shape
        if readings is None:
            readings = self.expected_readings(kinds, cells)
        per = np.ones(k) if counts is None else np.asarray(counts, dtype=np.float64)
        noise = self.team.noise
        out = []
        for t in range(self.team.n_sensors):
            own = kinds == t
            values = np.where(own, readings, 0.0)
            var = np.where(own, noise[t] / per, 1.0)
            block = np.zeros((B, k), dtype=np.int64)
            weight = np.zeros((B, k))
            active = own.copy()
            if self.use_h and with_h:
                for s in range(self.team.n_sensors):
                    mine = kinds == s
                    if s == t or not mine.any():
                        continue
                    models = [self.h[b][s] for b in range(B)]
                    m, tau2 = CorrelationModel.predict_many(models, readings, t)
                    values = np.where(mine, m, values)
                    active |= mine
                    if self.sources[t]:
                        rho = self.world.residuals[(s, t)].place_fraction
                        block[mine] = 1 + self.sources[t].index(s)
                        weight = np.where(mine, np.sqrt(rho * tau2), weight)
                        var = np.where(mine, (1.0 - rho) * tau2 / per, var)
                    else:
                        var = np.where(mine, tau2 / per, var)
            if present is not None:
                var = np.where(present, var, np.inf)
            out.append(FieldObservations(Sites(cells, block, weight), values, var, active))
        return out

    # ------------------------------------------------------------------ conditioning it
    def observe(
        self,
        robots: IntArray,
        cells: IntArray,
        readings: Array,
        first: bool = False,
        counts: IntArray | None = None,
        present: NDArray[np.bool_] | None = None,
    ):
        """Condition on the readings (B, k) of ``robots`` (k,) at ``cells`` (B, k).

        Algorithm 1, lines 9–12 (``first``: line 3, the first readings, without h_s):
        refine each mission's h_s with co-located readings, turn every reading of sensor
        s into pseudo-readings of the other fields (condition ``correlation``), and
        condition each field on its robots' readings and its pseudo-readings, one block
        update per field for all missions. ``counts``: readings that are means of
        several (:meth:`observations`). ``present`` (B, k): which robots take a reading
        (default all; the others' are no observation).
        """
        robots = np.asarray(robots, dtype=np.int64)
        kinds = self.team.sensors[robots]
        if not first and self.use_h and self.config.refine:
            self._refine(kinds, cells, readings, present)  # line 9
        grid_kinds = np.broadcast_to(kinds, cells.shape)
        if self.online is not None:  # the readings against the belief before them
            per = np.ones(len(kinds)) if counts is None else np.asarray(counts, np.float64)
            self.online.record(
                np.stack([f.mean[0] for f in self.fields]),
                np.stack([f.var[0] for f in self.fields]),
                self.team.noise[kinds] / per,
                kinds,
                cells[0],
                readings[0],
                None if present is None else present[0],
            )
        observed = self.observations(grid_kinds, cells, readings, not first, counts, present)
        for t, obs in enumerate(observed):
            cols = np.flatnonzero(obs.active[0])
            if not len(cols):
                continue
            cols = cols[np.argsort(kinds[cols] == t, kind="stable")]  # pseudo-readings first
            update = (obs.sites.take(cols), obs.values[:, cols], obs.noise[:, cols])
            self.fields[t].add(*update)
            if self.history is not None:
                per = np.ones(len(kinds)) if counts is None else np.asarray(counts, np.float64)
                self.history[t].append((*update, kinds[cols] == t, per[cols]))
            if self.settle_forms:
                self.fields[t] = settle(self.fields[t], self.rule)
        if first:
            for b in range(self.batch):
                for s, c, z in zip(
                    kinds.tolist(), cells[b].tolist(), readings[b].tolist(), strict=True
                ):
                    for key, waiting in self._unpaired[b].items():
                        if key[0] == s:
                            waiting[c] = z
        self._latent = None
        self._mapped = None

    # ------------------------------------------------------------------ saving it
    def state(self) -> tuple[dict, dict[str, Array]]:
        """Everything that conditioning has changed, as a JSON-able document and arrays
        (no pickle): each field's form and posterior, each mission's h_s, and the
        co-located readings not yet paired. :meth:`restore` on a belief built the same
        way gives one whose every later update has the same bits."""
        meta: dict = {"forms": [form_of(f) for f in self.fields], "h": []}
        arrays: dict[str, Array] = {}
        for t, f in enumerate(self.fields):
            arrays |= {f"f{t}.{k}": v for k, v in f.state_arrays().items()}
        for b in range(self.batch):
            metas = []
            for s, h in enumerate(self.h[b]):
                m, a = h.to_state()
                metas.append(m)
                arrays |= {f"h{b}.{s}.{k}": v for k, v in a.items()}
            meta["h"].append(metas)
            for (s, s2), waiting in self._unpaired[b].items():
                arrays[f"u{b}.{s}.{s2}.cell"] = np.fromiter(waiting, np.int64, len(waiting))
                arrays[f"u{b}.{s}.{s2}.z"] = np.fromiter(waiting.values(), np.float64)
        if self.discrepancy is not None:
            meta["discrepancy"], more = self.discrepancy.state()
            arrays |= more
        return meta, arrays

    def restore(self, meta: dict, arrays: dict[str, Array]) -> None:
        """Take the state :meth:`state` gave (a ValueError, KeyError or TypeError names
        what does not fit this belief)."""
        forms = meta["forms"]
        if len(forms) != len(self.fields) or len(meta["h"]) != self.batch:
            raise ValueError("the saved belief has another number of fields or missions")
        fields = []
        for t, (f, form) in enumerate(zip(self.fields, forms, strict=True)):
            if form != form_of(f):
                cap = int(np.shape(arrays[f"f{t}._cells"])[1])
                f = make_form(self.world, t, self.batch, cap, self.sources[t], form)
            f.load_state(
                {k[len(f"f{t}.") :]: v for k, v in arrays.items() if k.startswith(f"f{t}.")}
            )
            fields.append(f)
        h = []
        for b, metas in enumerate(meta["h"]):
            if len(metas) != len(self.h[b]):
                raise ValueError("the saved belief has another number of h_s models")
            h.append(
                [
                    CorrelationModel.from_state(
                        m,
                        {
                            k[len(f"h{b}.{s}.") :]: v
                            for k, v in arrays.items()
                            if k.startswith(f"h{b}.{s}.")
                        },
                    )
                    for s, m in enumerate(metas)
                ]
            )
        unpaired = []
        for b in range(self.batch):
            unpaired.append(
                {
                    key: dict(
                        zip(
                            arrays[f"u{b}.{key[0]}.{key[1]}.cell"].tolist(),
                            arrays[f"u{b}.{key[0]}.{key[1]}.z"].tolist(),
                            strict=True,
                        )
                    )
                    for key in self._unpaired[b]
                }
            )
        if self.discrepancy is not None and "discrepancy" in meta:
            self.discrepancy.restore(meta["discrepancy"], arrays)
        self.fields, self.h, self._unpaired = fields, h, unpaired
        self._latent = None
        self._mapped = None

    def _refine(
        self,
        kinds: IntArray,
        cells: IntArray,
        readings: Array,
        present: NDArray[np.bool_] | None = None,
    ) -> None:
        """Line 9: pair each reading with a reading of every other sensor in the same cell
        (this or an earlier step) that no reading of this sensor has been paired with
        yet, and refine both sensors' h: every co-located pair is used once. Robots not
        ``present`` (B, k) took no reading."""
        S = self.team.n_sensors
        for b in range(self.batch):
            pairs: list[list[tuple[float, int, float]]] = [[] for _ in range(S)]
            unpaired = self._unpaired[b]
            here = np.ones(len(kinds), dtype=bool) if present is None else present[b]
            for s, c, z, on in zip(
                kinds.tolist(), cells[b].tolist(), readings[b].tolist(), here.tolist(), strict=True
            ):
                if not on:
                    continue
                for s2 in range(S):
                    if s2 == s:
                        continue
                    waiting = unpaired[(s2, s)]
                    if c in waiting:
                        z2 = waiting.pop(c)
                        pairs[s].append((z, s2, z2))
                        pairs[s2].append((z2, s, z))
                    else:
                        unpaired[(s, s2)][c] = z
            for s in range(S):
                if pairs[s]:
                    self.h[b][s] = self.h[b][s].refine(pairs[s])


def _entries(kinds: IntArray, cells: IntArray, readings: Array):
    """(sensor, cell, reading) of each of one mission's readings, as Python numbers."""
    return zip(kinds.tolist(), cells.tolist(), readings.tolist(), strict=True)

"""A live mission: tell the belief what the boats read, ask where they go next.

The session runs Algorithm 1 on real readings. The readings told before the first
:meth:`Session.ask` are step 0 (line 3: each robot's own field only); every later
:meth:`Session.tell` is lines 8–13 for the readings it holds (h_s pseudo-readings,
refine, Ẑ, φ̂), and :meth:`Session.ask` is line 7 (the planner).

Readings count where they were taken: each fix is *snapped to its water cell* (the
cell's centre) and the reading conditions Ẑ there. The belief is defined on the cells,
so snapping costs nothing per reading; its error, a position error of at most half a
cell diagonal, is small against the fields' length scales (measured in
docs/decisions.md, ``scripts/snapping.py``). Several readings of a robot in one step
all count, each with the sensor's noise. A robot is planned from the cell of its latest
fix (by time), so a boat that has not reached its last waypoint is planned from where
it is.

With a distance budget the planner chooses only waypoints after which the way home fits
in what the boat has left less its reserve, and a boat heading home is sent its way
home (:mod:`aslap.field.budgets`).

The planner plans for the session's goal (``session new --goal``, kept in its
configuration: the map by default, and for sessions made before goals), and
:meth:`Session.status` reports it (:mod:`aslap.field.goal`).

Direct readings of the latent (:meth:`Session.tell_latent`, :mod:`aslap.field.latent`)
correct g's error δ where the session models it (``discrepancy`` "survey"): what is
mapped, scored and reported is then φ̂ = g(Ẑ) + δ (:meth:`TeamBelief.mapped`), while the
planner still reads g's part. They never move a boat.
"""

from __future__ import annotations

import numbers
from dataclasses import fields

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from aslap.belief.fields import DEFAULT_RULE, FormRule
from aslap.belief.team import Team, TeamBelief
from aslap.config import MissionConfig
from aslap.errors import InputError
from aslap.field.budgets import BoatBudgets, covered_metres
from aslap.field.goal import SessionGoal
from aslap.field.history import History
from aslap.field.latent import LatentSample, latent_arrays, next_sample
from aslap.field.log import LOG_COLUMNS, ReadingLog, place
from aslap.field.model import Model
from aslap.field.readings import to_arrays
from aslap.field.team import TellReport, parse_team
from aslap.models.discrepancy import DiscrepancyPrior
from aslap.planning.gain import SiteSet, latent_slopes
from aslap.planning.goals import Goal
from aslap.planning.registry import make_planner
from aslap.sim.streams import default_plan_rng, trial_rng

IntArray = NDArray[np.int64]


class Session:
    """One team's live mission on a :class:`~aslap.field.model.Model`.

    Use :meth:`create`; then alternate :meth:`tell` (readings) and :meth:`ask`
    (waypoints), and :meth:`tell_latent` whenever latent readings come (lab results
    after the mission too). :attr:`log` holds every accepted reading (with its cell, the
    :meth:`tell` call it came in and the step) and :attr:`latent_log` every accepted
    latent reading, from which :meth:`replay_log` rebuilds the same belief
    (:func:`aslap.field.store.open_session`).

    ``discrepancy_prior``: δ's prior as the session recorded it (``session.json``),
    instead of fitting it from the survey again.
    """

    def __init__(
        self,
        model: Model,
        team: list[tuple[str, int]],
        start_cells: IntArray,
        config: MissionConfig,
        seed: int,
        rule: FormRule = DEFAULT_RULE,
        timezone: str | None = None,
        discrepancy_prior: DiscrepancyPrior | None = None,
    ):
        world = model.world
        self.model, self.config, self.seed, self.rule = model, config, seed, rule
        self.team_spec = team
        index = {n: i for i, n in enumerate(world.observables)}
        sensors = np.concatenate([np.full(k, index[n], dtype=np.int64) for n, k in team])
        self.team = Team(sensors, np.array([m.noise for m in world.spatial]), world.observables)
        N = self.team.n_robots
        self.start_cells = np.asarray(start_cells, dtype=np.int64)
        if self.start_cells.shape != (N,):
            raise InputError(f"the team has {N} robot(s) but {len(self.start_cells)} start(s)")
        n = world.grid.n_cells
        if ((self.start_cells < 0) | (self.start_cells >= n)).any():
            got = self.start_cells.tolist()
            raise InputError(f"start cells must be water cells 0 to {n - 1}, got {got}")
        for f in fields(rule):  # a rule read from session.json would fail steps later
            v = getattr(rule, f.name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not v >= 0:
                raise InputError(f"the form rule's {f.name} must be a number ≥ 0, got {v!r}")
        if N > world.grid.n_cells:
            raise InputError(f"{N} robots but only {world.grid.n_cells} water cells")
        if config.propagation != "quadrature" or config.team_update != "simultaneous":
            raise InputError("a session plans with quadrature propagation and simultaneous moves")
        self.goal = Goal.of(config)
        self.goal.check(world)  # a level set's VALUE inside the survey's range
        self.timezone = timezone
        if discrepancy_prior is not None and config.discrepancy == "survey":
            model.use_discrepancy_prior(discrepancy_prior)
        self.belief = TeamBelief(world, self.team, config, 1, None, rule, settle_forms=True)
        self.planner = make_planner(config)
        # The planner's stream is the one `aslap simulate` gives a mission of this seed.
        self.plan_rng = default_plan_rng(trial_rng(seed, 0))
        self.steps = 0  # asks answered
        self._goal_now: tuple | None = None  # (state, SessionGoal): see goal_now
        self.batches = 0  # tells that brought readings
        self.last_time = np.full(N, -np.inf)
        self.position = self.start_cells.copy()
        # Metres each boat covered by its position stream, as a live link measured it
        # (``aslap fly``; 0: none measured): the budgets charge it where it is more than
        # the path of the readings' fixes (:meth:`covered`). Kept in state.json.
        self.stream_m = np.zeros(N)
        self.waypoints = self.start_cells.copy()
        self.gains = np.zeros(N)
        self._readings = ReadingLog()
        self._latent = ReadingLog()
        # The belief each plan was made on, per step (for maps).
        self.snapshots = History(self.team.n_sensors, world.grid.n_cells)
        self.budgets = BoatBudgets(world, config, self.start_cells) if config.has_budget else None
        self.notes: list[str] = []  # what the last ask decided about budgets, lines to print
        self._refit_lines: list[str] = []  # refits since the last ask (online kernels)

    @property
    def budget_m(self) -> np.ndarray | None:
        """Each boat's budget in metres (inf: none), or None without a budget."""
        return None if self.budgets is None else self.budgets.budget_m

    @property
    def home(self) -> IntArray | None:
        """Each boat's recovery cell, or None without a budget."""
        return None if self.budgets is None else self.budgets.home

    def way_home(self, robot: int) -> list[int]:
        """The cells of a shortest water way home from the boat's latest fix's cell, its
        recovery cell last (empty at home, or without a budget)."""
        if self.budgets is None:
            return []
        budget = self.budgets.live(self.covered())
        return budget.path_home(0, robot, int(self.position[robot]))

    # ------------------------------------------------------------------ making one
    @classmethod
    def create(
        cls,
        model: Model,
        team: str | dict[str, int] | list[tuple[str, int]],
        starts: list[tuple[float, float]],
        planner: str = MissionConfig.planner,
        *,
        seed: int = 0,
        horizon: int = 150,
        correlation: bool = True,
        objective: str | None = None,
        lookahead_depth: int | None = None,
        rule: FormRule = DEFAULT_RULE,
        timezone: str | None = None,
        budget: float | None = None,
        budget_per_robot: tuple[tuple[int, float], ...] = (),
        recover: tuple[str, ...] = (),
        reserve: float | None = None,
        discrepancy: str = "survey",
        online_kernels: str = "off",
        goal: str = "map",
        plan_for: str = "goal",
    ) -> Session:
        """A new session: ``team`` such as ``{"temp_c": 1, "ph": 1}`` (robots numbered
        in that order), one ``(lat, lon)`` start per robot (snapped to its water cell),
        the planner by name. ``horizon``: the steps expected (sizes the belief's storage,
        which grows if needed, and the GP form to start in; each field changes form as
        its readings grow). ``timezone``: the zone of readings whose times carry none.
        ``budget``, ``budget_per_robot``, ``recover``, ``reserve``: distance budgets
        (:class:`~aslap.config.MissionConfig`). ``discrepancy``: ``"survey"`` to model
        g's error δ, which latent readings correct (δ's prior is fitted from the survey
        now, unless the world has it already), or ``"off"``. ``online_kernels``:
        ``"map"`` to re-estimate each field's mean and kernel from the boats' readings
        (each refit in :attr:`refits`, and a line in :attr:`notes`). ``goal``, ``plan_for``:
        what the team samples for and whom the planner plans for (``--goal``,
        ``--plan-for``, :class:`~aslap.config.MissionConfig`); a level set's VALUE must
        lie inside the survey's range of the latent."""
        pairs = parse_team(team, model.world.observables)
        N = sum(k for _, k in pairs)
        if len(starts) != N:
            raise InputError(f"the team has {N} robot(s); give one start each, got {len(starts)}")
        lat = np.array([float(s[0]) for s in starts])
        lon = np.array([float(s[1]) for s in starts])
        cells, inside = model.cells_of(lat, lon)
        if not inside.all():
            r = int(np.flatnonzero(~inside)[0])
            raise InputError(f"start of robot {r} ({lat[r]:.6f}, {lon[r]:.6f}) is outside the area")
        config = MissionConfig(
            horizon=horizon,
            correlation=correlation,
            planner=planner,
            objective=objective,
            lookahead_depth=lookahead_depth,
            budget=budget,
            budget_per_robot=budget_per_robot,
            recover=recover,
            reserve=reserve,
            discrepancy=discrepancy,
            online_kernels=online_kernels,
            goal=goal,
            plan_for=plan_for,
        )
        return cls(model, pairs, cells, config, seed, rule, timezone)

    # ------------------------------------------------------------------ readings
    def robot_sensor(self, r: int) -> str:
        return self.team.names[int(self.team.sensors[r])]

    def tell(
        self, readings: pd.DataFrame, label: str = "readings", timezone: str | None = None
    ) -> TellReport:
        """Take in readings (columns ``robot, time, lat, lon, value``, physical units;
        times without a zone are in ``timezone``, else the session's, else refused).

        Readings with a fix outside the area, and repeats of a whole reading already
        taken (robot, time, fix and value), are dropped and counted; readings older than
        their robot's latest one are taken and counted (they cannot move it). If every
        fix is outside the area nothing is taken and an InputError says so. Nothing
        changes on any error."""
        cols = to_arrays(readings, self.team.n_robots, label, timezone or self.timezone)
        outside, dup, new = place(cols, self.model, self._readings, label, self.batches, self.steps)
        keep = ~outside & ~dup
        stale = keep & (cols["time"] < self.last_time[cols["robot"]])
        report = TellReport(
            int(keep.sum()), int(outside.sum()), int((~outside & dup).sum()), int(stale.sum())
        )
        if new is not None:
            self._absorb(new)
            self._readings.append(new)
        return report

    @property
    def n_readings(self) -> int:
        """Observable readings taken."""
        return self._readings.n

    @property
    def seen(self) -> set[tuple]:
        """The readings taken, as (robot, time, lat, lon, value) (for deduplication)."""
        return self._readings.seen

    @property
    def log(self) -> pd.DataFrame:
        """Every accepted reading, in the order taken: robot, time (s), lat, lon, value
        (physical units), cell, batch (the tell it came in), step (asks before it)."""
        return self._readings.frame

    # ------------------------------------------------------------------ latent readings
    @property
    def models_discrepancy(self) -> bool:
        """Whether the session models g's error δ (latent readings correct it)."""
        return self.belief.discrepancy is not None

    @property
    def latent_log(self) -> pd.DataFrame:
        """Every accepted latent reading, in the order taken: the columns of
        :attr:`log`, ``value`` in the latent's physical units, ``batch`` the observable
        tells before it."""
        return self._latent.frame

    @property
    def n_latent(self) -> int:
        """Latent readings taken."""
        return self._latent.n

    def require_discrepancy(self, label: str) -> None:
        """An InputError, naming ``label``, unless the session models δ."""
        if not self.models_discrepancy:
            raise InputError(
                f"{label}: this session does not model g's error (it was made with "
                "--discrepancy off, or by an aslap before latent readings), so latent "
                "readings cannot correct it; start one with aslap session new "
                "--discrepancy survey"
            )

    def tell_latent(
        self, readings: pd.DataFrame, label: str = "latent readings", timezone: str | None = None
    ) -> TellReport:
        """Take in direct readings of the latent (columns ``robot, time, lat, lon,
        value``, the latent's physical units; :mod:`aslap.field.latent`): each
        conditions δ at the water cell of its fix. Fixes outside the area and repeats of
        a whole latent reading already taken are dropped and counted; every fix outside
        the area, a session that does not model δ, or readings that are not the
        latent's (:func:`~aslap.field.latent.latent_arrays`) are an InputError. Nothing
        changes on any error. They never move a boat."""
        self.require_discrepancy(label)
        world = self.model.world
        cols = latent_arrays(readings, self.team.n_robots, label, world, timezone or self.timezone)
        outside, dup, new = place(cols, self.model, self._latent, label, self.batches, self.steps)
        keep = ~outside & ~dup
        report = TellReport(int(keep.sum()), int(outside.sum()), int((~outside & dup).sum()))
        if new is not None:
            self._absorb_latent(new)
            self._latent.append(new)
        return report

    def _absorb_latent(self, new: dict[str, np.ndarray]) -> None:
        """Condition δ on accepted latent readings, one by one in their order."""
        world = self.model.world
        z = world.scalers[world.latent].transform(np.asarray(new["value"], dtype=np.float64))
        cells = np.asarray(new["cell"], dtype=np.int64)
        self.belief.observe_latent(np.zeros(len(cells), dtype=np.int64), cells, z)

    def latent_sample(self) -> LatentSample | None:
        """Where the next latent sample would cut φ̂'s variance most, among the boats'
        cells (where each is, then where each goes next); None without δ."""
        return next_sample(self.belief, self.model, self.position, self.waypoints)

    def tracks(self) -> list[dict[str, np.ndarray]]:
        """Each robot's track in time order (equal times in log order): its start cell,
        then the place of every reading. Per robot the arrays ``lat``, ``lon``,
        ``cell``, ``value`` and ``time``; the start has no value or time (NaN)."""
        log = self.log
        slat, slon = self.model.cell_degrees(self.start_cells)
        order = np.argsort(log["time"].to_numpy(), kind="stable")
        robots = log["robot"].to_numpy()[order]
        cols = {c: log[c].to_numpy()[order] for c in ("lat", "lon", "cell", "value", "time")}
        out = []
        for r in range(self.team.n_robots):
            mine = robots == r
            first = {
                "lat": slat[r],
                "lon": slon[r],
                "cell": self.start_cells[r],
                "value": np.nan,
                "time": np.nan,
            }
            out.append({c: np.r_[first[c], cols[c][mine]] for c in cols})
        return out

    def _absorb(self, new: dict[str, np.ndarray]) -> None:
        """Condition the belief on accepted readings (sorted by time) and move the robots
        to their latest fixes.

        The readings of one sensor in one cell are one observation of their mean with
        the sensor's noise over their count (the exact GP update for independent noise
        at one place; see :meth:`TeamBelief.observations` for their pseudo-readings), so
        a step costs the same whether a sonde logged once or a hundred times per cell."""
        world = self.model.world
        robots = np.asarray(new["robot"], dtype=np.int64)
        kinds = self.team.sensors[robots]
        z = np.empty(len(robots))
        values = np.asarray(new["value"], dtype=np.float64)
        for s in np.unique(kinds):
            name = world.observables[s]
            z[kinds == s] = world.scalers[name].transform(values[kinds == s])
        cells = np.asarray(new["cell"], dtype=np.int64)
        _, first, group, counts = np.unique(
            kinds * world.grid.n_cells + cells,
            return_index=True,
            return_inverse=True,
            return_counts=True,
        )
        order = np.argsort(first, kind="stable")  # groups in the order of their first reading
        means = np.bincount(group, weights=z) / counts
        at = first[order]
        self.belief.observe(
            robots[at],
            cells[at][None, :],
            means[order][None, :],
            first=self.steps == 0,
            counts=counts[order],
        )
        if self.belief.online is not None:  # online kernels: the refits these readings call for
            before = len(self.belief.online.refits)
            self.belief = self.belief.refitted(self.batches)
            self._refit_lines += [self._refit_line(r) for r in self.refits[before:]]
        times = np.asarray(new["time"], dtype=np.float64)
        for r, t, c in zip(robots.tolist(), times.tolist(), cells.tolist(), strict=True):
            if t >= self.last_time[r]:
                self.last_time[r], self.position[r] = t, c
        self.batches += 1

    # ------------------------------------------------------------------ planning
    @property
    def refits(self) -> list:
        """With online kernels: every refit of a field so far
        (:class:`~aslap.belief.online.Refit`), in order."""
        return [] if self.belief.online is None else list(self.belief.online.refits)

    def _refit_line(self, r) -> str:
        name = self.model.world.observables[r.field]
        sc = self.model.world.scalers[name]
        b, a = r.before, r.after
        return (
            f"refit: {name}'s kernel from {r.readings} readings (p = {r.pvalue:.3g} over the "
            f"last {r.buffered}): mean {sc.inverse(b.mean):.4g} → {sc.inverse(a.mean):.4g}, "
            f"length scale {float(b.kernel.length_scale):.0f} → "
            f"{float(a.kernel.length_scale):.0f} m, "
            f"sd {np.sqrt(sc.inverse_variance(b.kernel.amplitude)):.3g} → "
            f"{np.sqrt(sc.inverse_variance(a.kernel.amplitude)):.3g}, {r.seconds:.2f} s"
        )

    def ask(self, robots=None) -> pd.DataFrame:
        """Every robot's next waypoint: robot, sensor, lat, lon, cell, and the expected
        gain of its reading there (the expected fall of φ̂'s variance, averaged over the
        water cells, in the latent's physical units²).

        ``robots``: only these robots get a new waypoint (a live team, whose boats
        arrive one at a time); the others keep theirs. The plan is the team's all the
        same, made from every robot's latest fix."""
        self._snapshot()
        grid = self.model.world.grid
        budget = None if self.budgets is None else self.budgets.live(self.covered())
        nxt = self.planner.plan(
            self.belief, self.team, self.position[None, :], grid, [self.plan_rng], None, budget
        )
        self.notes = []
        if budget is not None:
            steered, self.notes = self.budgets.steer(budget, self.position, nxt[0])
            nxt = steered[None, :]
        self.notes, self._refit_lines = self._refit_lines + list(self.notes), []
        if robots is None:
            self.waypoints = nxt[0].copy()
        else:
            new = np.asarray(sorted(set(int(r) for r in robots)), dtype=np.int64)
            self.waypoints = self.waypoints.copy()
            self.waypoints[new] = nxt[0][new]
        self.gains = self._gains(self.waypoints)
        self.steps += 1
        return self.waypoint_table()

    def covered(self) -> np.ndarray:
        """Metres each boat has covered (N,): from its start cell's centre through its
        readings' fixes in time order (:func:`~aslap.field.budgets.covered_metres`), or
        what its position stream covered (:attr:`stream_m`, measured in flight) where
        that is more: a boat that moves without reading is charged all the same."""
        log = self.log
        xy = self.model.to_metres(log["lat"].to_numpy(), log["lon"].to_numpy())
        fixes = covered_metres(log, xy, self.model.world.grid.centres[self.start_cells])
        return np.maximum(fixes, self.stream_m)

    def budget_status(self) -> list[dict] | None:
        """Per boat: its budget, budget left, distance home and reserve (metres), and
        whether it is heading home or home for good (:class:`BoatBudgets`); None
        without a budget."""
        return None if self.budgets is None else self.budgets.status(self.position, self.covered())

    def _snapshot(self) -> None:
        now = self.belief.mapped()  # φ̂ as it is mapped (with δ where it is modelled)
        b = self.belief
        self.snapshots.append((self.steps, b.zmean()[0], b.zvar()[0], now.mean[0], now.var[0]))

    @property
    def history(self) -> list[tuple]:
        """The belief each plan was made on (:mod:`aslap.field.history`)."""
        return self.snapshots.all()

    def latent_history(self, history: list | None = None) -> dict[str, np.ndarray]:
        """The belief per step (:attr:`history`, or the snapshots given), normalised
        units: ``steps`` (T,), ``zmean``, ``zvar`` (T, S, n), φ̂'s ``mean`` and ``var``
        (T, n) as the session computed φ̂ at each step."""
        history = self.history if history is None else history
        steps = np.array([h[0] for h in history], dtype=np.int64)
        zmean, zvar, mean, var = (np.stack([h[i] for h in history]) for i in range(1, 5))
        return {"steps": steps, "zmean": zmean, "zvar": zvar, "mean": mean, "var": var}

    def _gains(self, cells: IntArray) -> np.ndarray:
        sites = SiteSet(self.belief, self.team.sensors[None, :], cells[None, :])
        g = sites.gains(latent_slopes(self.belief))[0]
        world = self.model.world
        return world.scalers[world.latent].inverse_variance(g / world.grid.n_cells)

    def waypoint_table(self) -> pd.DataFrame:
        lat, lon = self.model.cell_degrees(self.waypoints)
        return pd.DataFrame(
            {
                "robot": np.arange(self.team.n_robots),
                "sensor": [self.robot_sensor(r) for r in range(self.team.n_robots)],
                "lat": lat,
                "lon": lon,
                "cell": self.waypoints,
                "expected_gain": self.gains,
            }
        )

    # ------------------------------------------------------------------ reading it
    def latent(self):
        """φ̂ at every water cell as it is mapped (:meth:`TeamBelief.mapped`: with δ
        where the session models it), physical units: (mean, sd), each (n,)."""
        world = self.model.world
        now = self.belief.mapped()
        sc = world.scalers[world.latent]
        return sc.inverse(now.mean[0]), np.sqrt(sc.inverse_variance(now.var[0]))

    def goal_now(self) -> SessionGoal:
        """The goal on the belief as it is now, made once per state (steps, readings,
        latent readings): the maps, the step's line, status and the report all read it,
        and an extreme's 1000 joint draws are its dear part."""
        state = (self.steps, self.n_readings, self.n_latent)
        if self._goal_now is None or self._goal_now[0] != state:
            self._goal_now = (state, SessionGoal(self))
        return self._goal_now[1]

    def status(self) -> dict:
        """Readings per robot, current waypoints and positions, φ̂'s mean and max sd;
        with δ, the latent readings and where the next would pay most; the goal
        (:meth:`~aslap.field.goal.SessionGoal.status`: a level set's areas, an extreme's
        place)."""
        mean, sd = self.latent()
        sample = self.latent_sample()
        counts = self.log["robot"].value_counts()
        wp = self.waypoint_table()
        plat, plon = self.model.cell_degrees(self.position)
        budgets = self.budget_status()
        return {
            "step": self.steps,
            "readings": self.n_readings,
            "latent": self.model.world.latent,
            "latent_sd_mean": float(sd.mean()),
            "latent_sd_max": float(sd.max()),
            "discrepancy": self.config.discrepancy,
            "latent_readings": self.n_latent,
            "latent_sample": None if sample is None else sample.to_dict(),
            "online_kernels": self.config.online_kernels,
            "refits": [r.to_dict() for r in self.refits],
            "goal": self.goal_now().status(),
            "robots": [
                {
                    "robot": r,
                    "sensor": self.robot_sensor(r),
                    "readings": int(counts.get(r, 0)),
                    "position": {"lat": float(plat[r]), "lon": float(plon[r])},
                    "waypoint": {
                        "lat": float(wp.lat[r]),
                        "lon": float(wp.lon[r]),
                        "cell": int(wp.cell[r]),
                        "expected_gain": float(wp.expected_gain[r]),
                    },
                }
                | ({} if budgets is None else {"budget": budgets[r]})
                for r in range(self.team.n_robots)
            ],
        }

    # ------------------------------------------------------------------ restoring it
    def replay_log(
        self, log: pd.DataFrame, plan: bool = False, latent: pd.DataFrame | None = None
    ) -> None:
        """Take the readings of a saved log (and ``latent``, the saved latent log) again,
        in their batches and steps: the belief comes out as it was. A latent reading
        comes after the observable tells its ``batch`` counts, in its step, as it came
        (δ's hyperparameters are re-estimated against g's part as it was then). With
        ``plan``, also ask after every step, as the session did, which restores the
        waypoints and the planner's stream (recovery); without, the caller restores
        them."""
        events = [((int(s), int(b), 0), rows) for (s, b), rows in log.groupby(["step", "batch"])]
        if latent is not None:
            groups = latent.groupby(["step", "batch"])
            events += [((int(s), int(b), 1), rows) for (s, b), rows in groups]
        events.sort(key=lambda event: event[0])
        for i, ((step, _, kind), rows) in enumerate(events):
            self.steps = step
            new = {c: rows[c].to_numpy() for c in LOG_COLUMNS}
            if kind == 0:
                self._absorb(new)
                self._readings.append(new)
            else:
                self._absorb_latent(new)
                self._latent.append(new)
            if i + 1 == len(events) or events[i + 1][0][0] != step:
                if plan:
                    self.ask()
                else:
                    self._snapshot()  # the belief the step's plan was made on

    # ------------------------------------------------------------------ checkpoints
    def state(self) -> tuple[dict, dict[str, np.ndarray]]:
        """The session between steps as a JSON-able document and arrays (no pickle):
        the belief (:meth:`TeamBelief.state`), the log and where each robot is. With
        the waypoints and the planner's stream (``state.json``), :meth:`restore` gives
        back a session whose next steps have the same bits."""
        meta, arrays = self.belief.state()
        arrays |= self._readings.arrays("log")
        if self.models_discrepancy:
            arrays |= self._latent.arrays("latent")
        arrays |= {"last_time": self.last_time.copy(), "position": self.position.copy()}
        meta |= {"steps": self.steps, "batches": self.batches}
        return meta, arrays

    def restore(self, meta: dict, arrays: dict[str, np.ndarray]) -> None:
        """Take the state :meth:`state` gave, on a session made the same way (a
        ValueError, KeyError or TypeError names what does not fit)."""
        N = self.team.n_robots
        readings, latent = ReadingLog(), ReadingLog()
        readings.restore(arrays, "log")
        if "latent.robot" in arrays:
            latent.restore(arrays, "latent")
        last_time, position = np.asarray(arrays["last_time"]), np.asarray(arrays["position"])
        if last_time.shape != (N,) or position.shape != (N,) or position.dtype != np.int64:
            raise ValueError("the saved positions do not fit the team")
        d = self.belief.discrepancy
        if d is None and latent.n:
            raise ValueError("latent readings saved in a session that does not model δ")
        self.belief.restore(meta, arrays)
        if d is not None and d.count(0) != latent.n:
            raise ValueError("the saved latent readings do not match δ's")
        self._readings, self._latent = readings, latent
        self.last_time = last_time.astype(np.float64)
        self.position = position.copy()
        self.steps, self.batches = int(meta["steps"]), int(meta["batches"])

"""Configuration as data: frozen dataclasses with defaults and validation.

Every value a command-line option can set lives here, so a run is fully described by
its resolved configuration (written into every output with :func:`to_dict`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from aslap.errors import InputError

PROPAGATIONS = ("quadrature", "monte-carlo")
STARTS = ("center", "random")
TEAM_UPDATES = ("simultaneous", "sequential")
CONDITIONS = ("correlation", "independent")
PSEUDO_ERRORS = ("place", "visit")
# How a budget enters the planning: every move planned within it (the planners'
# constraint), or the naive rule (plan freely, turn home when the budget runs out).
BUDGET_RULES = ("plan", "turn-home")
# MissionConfig fields that belong to one planner or another (None: not given).
PLANNER_OPTIONS = ("objective", "lookahead_depth")
MAX_LOOKAHEAD = 4
# The names the configuration accepts, each planner with the options it takes. They live
# here, at the bottom, so that configuration never imports the code it configures:
# aslap.planning.registry maps each name to its class, and a test checks that the
# classes take these options and this default depth.
PLANNERS: dict[str, tuple[str, ...]] = {
    "paper": ("objective",),
    "info-gain": (),
    "lookahead": ("lookahead_depth",),
}
OBJECTIVES = ("total", "epistemic")
DEFAULT_LOOKAHEAD = 2
# The parts of a survey the models can be learned from (aslap.world.splits).
FIT_SPLITS = ("none", "legs", "halves")
# The largest --mission-day shift (aslap.data.synthetic.mission_day_fields), in survey sds.
MAX_MISSION_DAY = 5.0
# Who decides where the direct latent samples are taken (aslap.sim.latent_samples): the
# planner, by their value per step spent, or a naive rule to compare with.
LATENT_RULES = ("plan", "random", "spread")
# g's error δ: left out (today's belief), or a spatial GP with the survey's prior.
DISCREPANCIES = ("off", "survey")
# The observable fields' kernels and means: fixed (the survey's) or re-estimated online.
ONLINE_KERNELS = ("off", "map")
# What the team samples for (aslap.planning.goals): the whole map (the paper's), a level
# set of the latent (``below:VALUE``, ``above:VALUE``, VALUE in the latent's own units),
# or where the latent is highest or lowest.
GOALS = ("map", "below", "above", "max", "min")
LEVEL_GOALS = ("below", "above")
# Whom the planner plans for: the goal, or the map (the goal's metrics still scored).
PLAN_FOR = ("goal", "map")


def _positive_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(f"{name} must be a positive integer, got {value!r}")


def _metres(name: str, value: Any, zero: bool = False, given: str | None = None) -> float:
    """A distance: a finite number of metres, positive (``zero``: or 0), as a float;
    ``given``: the value as the user wrote it, for the message."""
    kind = "a number of metres ≥ 0" if zero else "a positive number of metres"
    ok = not isinstance(value, bool) and isinstance(value, int | float)
    if not (ok and math.isfinite(value) and (value >= 0 if zero else value > 0)):
        raise InputError(f"{name} must be {kind}, got {given or repr(value)}")
    return float(value)


def parse_metres(name: str, text: str, zero: bool = False) -> float:
    """A distance given as text (a command-line option), checked by :func:`_metres`."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    return _metres(name, value, zero, repr(text))


def parse_budget_per_robot(text: str) -> tuple[tuple[int, float], ...]:
    """``"0=800,1=600"``: robot index = metres, checked."""
    out: dict[int, float] = {}
    for part in (p.strip() for p in text.split(",")):
        robot, eq, metres = part.partition("=")
        if not eq or not robot.strip().isdigit():
            raise InputError(
                f"--budget-per-robot must look like ROBOT=METRES,… (e.g. 0=800,1=600), got {text!r}"
            )
        r = int(robot)
        if r in out:
            raise InputError(f"--budget-per-robot names robot {r} twice")
        out[r] = parse_metres(f"--budget-per-robot robot {r}", metres.strip())
    return tuple(sorted(out.items()))


def parse_lat_lon(option: str, text: str, other: str = "") -> tuple[float, float]:
    """``LAT,LON`` in degrees given to ``option``, checked (``other``: what else the
    option takes, for the message)."""
    try:
        lat, lon = (float(p) for p in text.split(","))
    except ValueError:
        raise InputError(
            f"{option} must be {other}LAT,LON in degrees (e.g. 45.54,-73.15), got {text!r}"
        ) from None
    if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
        raise InputError(f"{option} {text}: latitude must be within ±90° and longitude ±180°")
    return lat, lon


def parse_recover(text: str) -> str:
    """A ``--recover`` value: ``start`` or ``LAT,LON`` in degrees, normalised."""
    if text.strip().lower() == "start":
        return "start"
    lat, lon = parse_lat_lon("--recover", text, "'start' or ")
    return f"{lat!r},{lon!r}"


def parse_goal(text: Any) -> tuple[str, float | None]:
    """A ``--goal``: ``map``, ``max``, ``min``, ``below:VALUE`` or ``above:VALUE`` (VALUE
    a finite number in the latent's own units) as (kind, VALUE or None), checked."""
    if not isinstance(text, str):
        raise InputError(f"--goal must be text such as below:140 or max, got {text!r}")
    kind, colon, value = (p.strip() for p in text.strip().partition(":"))
    kind = kind.lower()
    if kind not in GOALS:
        raise InputError(f"unknown goal {text!r}; valid: map, below:VALUE, above:VALUE, max, min")
    if kind not in LEVEL_GOALS:
        if colon:
            raise InputError(f"--goal {kind} takes no value, got {text!r}")
        return kind, None
    if not value:
        raise InputError(
            f"--goal {kind}: needs a value in the latent's units, e.g. {kind}:140, got {text!r}"
        )
    try:
        number = float(value)
    except ValueError:
        number = math.nan
    if not math.isfinite(number):
        raise InputError(f"--goal {kind}: the value must be a finite number, got {value!r}")
    return kind, number


def goal_text(kind: str, value: float | None) -> str:
    """The canonical text of a goal (what configurations and results keep)."""
    return kind if value is None else f"{kind}:{value!r}"


def _choice(name: str, value: str, valid: tuple[str, ...]) -> None:
    if value not in valid:
        raise InputError(f"unknown {name} {value!r}; valid: {', '.join(valid)}")


@dataclass(frozen=True)
class ScenarioConfig:
    """Where the world comes from and how it is discretised.

    Parameters
    ----------
    data : str
        ``"synthetic"`` (built-in scenario), ``"lac-hertel"`` (the cached Lac Hertel
        survey) or a path to a CSV survey.
    observables : tuple of str or None
        Columns measured by the robots, one sensor type each (S of them). ``None`` takes
        the scenario's default.
    latent : str or None
        Column of the latent field φ. ``None`` takes the scenario's default.
    grid : (rows, cols) or None
        Grid over the survey's bounding box. Exclusive with ``cell_size``.
    cell_size : float or None
        Square cell side in metres. With neither ``grid`` nor ``cell_size`` the longest
        side of the bounding box gets :attr:`default_cells_long_side` cells.
    seed : int
        Seed of the synthetic scenario and of everything random downstream.
    lat_column, lon_column : str or None
        Latitude/longitude columns of a CSV survey; detected when ``None``.
    fit_split : str
        The part of the survey the team's models are learned from: ``"none"`` (all),
        ``"legs"`` (every other leg of the track) or ``"halves"`` (one half of the
        lake); the truth always uses every sample (:mod:`aslap.world.splits`).
    mission_day : float
        SHIFT, from 0 to 5 (``--mission-day``; synthetic scenario only): the truth the
        missions are scored against is the lake on a mission day, its fields a variant
        of the survey's that drifts further with SHIFT (the models are still learned on
        the survey; :func:`aslap.data.synthetic.mission_day_fields`). 0: the survey's
        lake (off).
    """

    data: str = "synthetic"
    observables: tuple[str, ...] | None = None
    latent: str | None = None
    grid: tuple[int, int] | None = None
    cell_size: float | None = None
    seed: int = 0
    lat_column: str | None = None
    lon_column: str | None = None
    fit_split: str = "none"
    default_cells_long_side: int = 25
    mission_day: float = 0.0

    def __post_init__(self) -> None:
        if self.grid is not None and self.cell_size is not None:
            raise InputError("give either --grid or --cell-size, not both")
        if self.grid is not None:
            if len(self.grid) != 2:
                raise InputError(f"--grid must be ROWSxCOLS, got {self.grid!r}")
            for v in self.grid:
                _positive_int("--grid rows and columns", v)
            if self.grid[0] * self.grid[1] < 2:
                raise InputError("--grid must have at least 2 cells")
        if self.cell_size is not None and not (self.cell_size > 0):
            raise InputError(
                f"--cell-size must be a positive number of metres, got {self.cell_size}"
            )
        if self.observables is not None:
            if len(self.observables) < 1:
                raise InputError("--observables needs at least one column")
            if len(set(self.observables)) != len(self.observables):
                raise InputError(
                    f"--observables lists a column twice: {','.join(self.observables)}"
                )
            if self.latent is not None and self.latent in self.observables:
                raise InputError(f"the latent column {self.latent!r} is also an observable")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"--seed must be a non-negative integer, got {self.seed!r}")
        _positive_int("default_cells_long_side", self.default_cells_long_side)
        _choice("fit split", self.fit_split, FIT_SPLITS)
        self._check_mission_day()

    def _check_mission_day(self) -> None:
        shift = self.mission_day
        ok = not isinstance(shift, bool) and isinstance(shift, int | float)
        if not (ok and math.isfinite(shift) and 0 <= shift <= MAX_MISSION_DAY):
            raise InputError(
                f"--mission-day must be a number from 0 (off) to {MAX_MISSION_DAY:g}, got {shift!r}"
            )
        object.__setattr__(self, "mission_day", float(shift))
        if shift > 0 and self.data != "synthetic":
            raise InputError(
                "--mission-day needs the synthetic scenario (on real data use --fit-split)"
            )


@dataclass(frozen=True)
class MissionConfig:
    """One mission of the team (the paper's Algorithm 1).

    Parameters
    ----------
    horizon : int
        T, the number of moves after the first measurement (steps 0..T are scored).
    robots_per_sensor : int
        N_s, robots carrying each sensor type; N = S · N_s.
    correlation : bool
        Use the correlation models h_s (Algorithm 1, line 11): condition ``correlation``;
        without: condition ``independent``.
    planner : str
        A name from :data:`PLANNERS`: ``"lookahead"`` (the
        default, the best measured: docs/results.md), ``"info-gain"``, or ``"paper"``,
        the paper's myopic planner.
    objective : str or None
        The paper planner's score at candidate cells: ``"total"`` latent variance (the
        paper's text, the default) or ``"epistemic"`` (only the part of it that
        measuring reduces). Only for planners that take it.
    lookahead_depth : int or None
        Moves per plan of the ``"lookahead"`` planner (default 2, at most 4).
    propagation : str
        How Ẑ's uncertainty is pushed through g: ``"quadrature"`` (deterministic, the
        default: the exact Gaussian expectation of g's lattice interpolant, looked up in
        precomputed tables; docs/decisions.md) or ``"monte-carlo"`` (the paper's
        sampling).
    quadrature_points : int
        Gauss–Hermite nodes per observable dimension, used only where g has no tables
        (e.g. :meth:`LatentMap.moments` for an untabulated g).
    mc_samples : int
        Monte Carlo samples per cell when ``propagation="monte-carlo"``.
    sensor_noise : bool
        Add Gaussian noise with the fitted sensor-noise variance to every reading.
    refine : bool
        Update h_s online from co-located readings (Algorithm 1, line 9), each pair of
        co-located readings once.
    team_update : str
        ``"simultaneous"``: all robots choose from the same belief, then all readings
        are added (Algorithm 1 as written). ``"sequential"``: robots choose one after
        another, each after the belief has taken the readings of those before it.
    pseudo_errors : str
        Where the error of an h_s pseudo-reading belongs: ``"place"`` (shared by every
        pseudo-reading at the same and nearby places; the default, docs/decisions.md) or
        ``"visit"`` (independent per reading, the paper's Algorithm 1 read literally).
    budget : float or None
        The distance in metres each robot may travel (``--budget``); None: no limit.
        Every planner then only makes moves after which the robot can still reach its
        recovery cell, and a robot's mission ends there (docs/decisions.md, "budgets").
    budget_per_robot : tuple of (robot, metres)
        Budgets of single robots (``--budget-per-robot 0=800,1=600``), over ``budget``.
    recover : tuple of str
        Where robots must end: ``"start"`` (their start cell, the default) or
        ``"LAT,LON"``; one value for every robot, or one per robot.
    reserve : float or None
        In a field session, the metres each boat keeps in hand beyond its way home
        (``--reserve``; None: 10 % of its budget): once its budget left falls below its
        distance home plus this margin, its next waypoint starts its way home.
    budget_rule : str
        ``"plan"`` (the default): the planners choose only moves after which the way
        home fits. ``"turn-home"``: the naive rule to compare with; the planner chooses
        freely, and a robot whose free choice would leave it short of the way home takes
        the first step of a shortest way home instead.
    latent_samples : int
        K, the direct readings of the latent the team may take (``--latent-samples``,
        0 to the horizon), each with the noise of the survey's latent column; the robot
        that takes one stays ``latent_dwell`` steps in its cell without other readings.
    latent_dwell : int
        Steps a latent sample holds its robot (``--latent-dwell``, default 2).
    latent_rule : str
        Who decides when, where and by whom: ``"plan"`` (the planner, by the fall of
        φ̂'s variance per step spent against the observable readings given up),
        ``"random"`` (K random water cells) or ``"spread"`` (K cells placed to fill the
        water before the mission); with the naive rules the nearest free robot goes
        to each cell in turn.
    discrepancy : str or None
        g's error δ (docs/decisions.md, "g's error"): ``"survey"`` (a spatial GP whose
        prior comes from the survey's held-out residuals, re-estimated from the latent
        readings) or ``"off"`` (φ̂ = g(Ẑ), as before). None: ``"survey"`` with latent
        samples, else ``"off"``.
    online_kernels : str
        ``"map"``: re-estimate each observable field's mean, variance, length scale and
        noise from the team's own readings, the survey's values as the prior
        (:mod:`aslap.gp.online`); ``"off"``: the survey's (the default).
    goal : str
        What the team samples for (``--goal``, :mod:`aslap.planning.goals`): ``"map"``
        (φ̂ everywhere, the default), ``"below:VALUE"`` / ``"above:VALUE"`` (where the
        latent is below or above VALUE, in its own units) or ``"max"`` / ``"min"``
        (where it is highest or lowest). Kept in canonical form (:func:`goal_text`).
    plan_for : str
        ``"goal"`` (the default): the planners score moves for the goal; ``"map"``: they
        plan as for the map while the goal's metrics are scored (``--plan-for map``, to
        compare the two planners on the goal's metrics).
    """

    horizon: int = 150
    robots_per_sensor: int = 1
    correlation: bool = True
    planner: str = "lookahead"
    objective: str | None = None
    lookahead_depth: int | None = None
    propagation: str = "quadrature"
    quadrature_points: int = 5
    mc_samples: int = 64
    sensor_noise: bool = True
    refine: bool = True
    team_update: str = "simultaneous"
    pseudo_errors: str = "place"
    budget: float | None = None
    budget_per_robot: tuple[tuple[int, float], ...] = ()
    recover: tuple[str, ...] = ()
    reserve: float | None = None
    budget_rule: str = "plan"
    latent_samples: int = 0
    latent_dwell: int = 2
    latent_rule: str = "plan"
    discrepancy: str | None = None
    online_kernels: str = "off"
    goal: str = "map"
    plan_for: str = "goal"

    def __post_init__(self) -> None:
        _positive_int("--horizon", self.horizon)
        object.__setattr__(self, "goal", goal_text(*parse_goal(self.goal)))
        _choice("--plan-for", self.plan_for, PLAN_FOR)
        self._check_budget()
        self._check_latent()
        _positive_int("--robots-per-sensor", self.robots_per_sensor)
        self._check_planner()
        _choice("propagation", self.propagation, PROPAGATIONS)
        _choice("team update", self.team_update, TEAM_UPDATES)
        _choice("pseudo-reading error model", self.pseudo_errors, PSEUDO_ERRORS)
        _positive_int("quadrature_points", self.quadrature_points)
        _positive_int("mc_samples", self.mc_samples)

    def _check_budget(self) -> None:
        if self.budget is not None:
            object.__setattr__(self, "budget", _metres("--budget", self.budget))
        pairs = []
        for item in self.budget_per_robot:
            if not isinstance(item, tuple | list) or len(item) != 2:
                raise InputError(f"a per-robot budget must be (robot, metres), got {item!r}")
            robot, metres = item
            if isinstance(robot, bool) or not isinstance(robot, int) or robot < 0:
                raise InputError(f"--budget-per-robot: unknown robot {robot!r}")
            pairs.append((robot, _metres(f"--budget-per-robot robot {robot}", metres)))
        if len({r for r, _ in pairs}) != len(pairs):
            raise InputError("--budget-per-robot names a robot twice")
        object.__setattr__(self, "budget_per_robot", tuple(sorted(pairs)))
        if isinstance(self.recover, str):
            object.__setattr__(self, "recover", (self.recover,))
        recover = tuple(parse_recover(str(r)) for r in self.recover)
        object.__setattr__(self, "recover", recover)
        if recover and not self.has_budget:
            raise InputError("--recover needs --budget or --budget-per-robot")
        _choice("budget rule", self.budget_rule, BUDGET_RULES)
        if self.reserve is not None:
            if not self.has_budget:
                raise InputError("--reserve needs --budget or --budget-per-robot")
            object.__setattr__(self, "reserve", _metres("--reserve", self.reserve, zero=True))

    def _check_latent(self) -> None:
        k = self.latent_samples
        if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= self.horizon:
            raise InputError(
                f"--latent-samples must be a whole number from 0 to the horizon "
                f"({self.horizon}), got {k!r}"
            )
        _positive_int("--latent-dwell", self.latent_dwell)
        _choice("latent-sample rule", self.latent_rule, LATENT_RULES)
        if self.discrepancy is None:
            object.__setattr__(self, "discrepancy", "survey" if k else "off")
        _choice("discrepancy", self.discrepancy, DISCREPANCIES)
        if k and self.discrepancy == "off":
            raise InputError("--latent-samples needs --discrepancy survey (they correct g's error)")
        _choice("online kernels", self.online_kernels, ONLINE_KERNELS)
        if k and self.has_budget:
            raise InputError(
                "--latent-samples does not run with a budget yet (a dwell spends no distance)"
            )

    @property
    def has_budget(self) -> bool:
        """Whether any robot has a distance budget."""
        return self.budget is not None or bool(self.budget_per_robot)

    def _check_planner(self) -> None:
        _choice("planner", self.planner, tuple(PLANNERS))
        options = PLANNERS[self.planner]
        for option in PLANNER_OPTIONS:
            if getattr(self, option) is not None and option not in options:
                takes = ", ".join(f"--{o.replace('_', '-')}" for o in options) or "none"
                raise InputError(
                    f"--{option.replace('_', '-')} is not an option of planner "
                    f"{self.planner!r} (its options: {takes})"
                )
        if "objective" in options:
            if self.objective is None:
                object.__setattr__(self, "objective", "total")
            _choice("objective", self.objective, OBJECTIVES)
        if "lookahead_depth" in options:
            if self.lookahead_depth is None:
                object.__setattr__(self, "lookahead_depth", DEFAULT_LOOKAHEAD)
            _positive_int("--lookahead-depth", self.lookahead_depth)
            if self.lookahead_depth > MAX_LOOKAHEAD:
                raise InputError(
                    f"--lookahead-depth must be at most {MAX_LOOKAHEAD} (8^K paths per robot), "
                    f"got {self.lookahead_depth}"
                )

    @property
    def goal_kind(self) -> str:
        """The goal's kind: map, below, above, max or min."""
        return self.goal.partition(":")[0]

    @property
    def goal_value(self) -> float | None:
        """A level set's VALUE in the latent's own units (None for the other goals)."""
        return parse_goal(self.goal)[1]

    @property
    def planning_goal(self) -> str:
        """The goal the planners score moves for: ``goal``, or ``"map"`` with
        ``plan_for="map"``."""
        return "map" if self.plan_for == "map" else self.goal

    @property
    def condition(self) -> str:
        return "correlation" if self.correlation else "independent"


@dataclass(frozen=True)
class ExperimentConfig:
    """Many missions from random starts, each under every condition."""

    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    trials: int = 200
    conditions: tuple[str, ...] = CONDITIONS
    workers: int = 0

    def __post_init__(self) -> None:
        _positive_int("--trials", self.trials)
        if not self.conditions:
            raise InputError("an experiment needs at least one condition")
        for c in self.conditions:
            _choice("condition", c, CONDITIONS)
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 0:
            raise InputError(
                f"--workers must be 0 (all cores) or a positive integer, got {self.workers!r}"
            )


def to_dict(config: Any) -> dict[str, Any]:
    """A JSON-ready dictionary of a (nested) configuration dataclass."""
    out = dataclasses.asdict(config)

    def fix(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: fix(x) for k, x in v.items()}
        if isinstance(v, tuple | list):
            return [fix(x) for x in v]
        return v

    return fix(out)


def parse_grid(text: str) -> tuple[int, int]:
    """Parse ``"ROWSxCOLS"`` into a pair of ints, with a clear error."""
    parts = text.lower().split("x")
    try:
        rows, cols = (int(p) for p in parts)
    except ValueError:
        raise InputError(f"--grid must look like ROWSxCOLS (e.g. 20x30), got {text!r}") from None
    return rows, cols

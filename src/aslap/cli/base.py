"""What every command shares: the ``aslap`` group, the world and scenario options,
and turning them into configurations and worlds."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import click

from aslap.config import (
    BUDGET_RULES,
    DISCREPANCIES,
    LATENT_RULES,
    OBJECTIVES,
    ONLINE_KERNELS,
    PLAN_FOR,
    PLANNERS,
    PROPAGATIONS,
    PSEUDO_ERRORS,
    TEAM_UPDATES,
    MissionConfig,
    ScenarioConfig,
    parse_budget_per_robot,
    parse_grid,
    parse_lat_lon,
    parse_metres,
)
from aslap.errors import InputError
from aslap.version import __version__


def needs_live(command: str) -> None:
    """``command`` talks MAVLink through pymavlink, an optional dependency (the ``live``
    extra: the quick start does not carry it): a one-line error naming the install when
    it is missing."""
    if importlib.util.find_spec("pymavlink") is None:
        raise InputError(
            f"aslap {command} talks MAVLink through pymavlink, which is not installed: "
            "pip install 'aslap[live]'"
        )


def apply_options(f, opts):
    for opt in reversed(opts):
        f = opt(f)
    return f


def signing_options(f):
    """``--signing-key`` and ``--signing-passphrase-file`` (MAVLink 2 signing), read by
    :func:`aslap.live.signing.key_of`."""
    opts = [
        click.option(
            "--signing-key",
            type=click.Path(path_type=Path),
            default=None,
            help="MAVLink 2 signing: a file holding the 32-byte key (raw or 64 hex digits). "
            "Everything sent is signed; nothing unsigned or badly signed is taken.",
        ),
        click.option(
            "--signing-passphrase-file",
            type=click.Path(path_type=Path),
            default=None,
            help="MAVLink 2 signing with the key ground stations derive from a passphrase "
            "(SHA-256 of it, as MAVProxy's signing setup), read from this file.",
        ),
    ]
    return apply_options(f, opts)


def world_options(f):
    """Options that shape a world: the survey, the grid, the fit."""
    opts = [
        click.option(
            "--data",
            default="synthetic",
            show_default=True,
            help="synthetic | lac-hertel | PATH to a survey CSV.",
        ),
        click.option(
            "--observables",
            default=None,
            help="Comma-separated sensor columns, one sensor type each.",
        ),
        click.option("--latent", default=None, help="The latent column."),
        click.option(
            "--grid",
            "grid",
            default=None,
            metavar="ROWSxCOLS",
            help="Grid over the survey's bounding box.",
        ),
        click.option(
            "--cell-size",
            type=float,
            default=None,
            metavar="METRES",
            help="Square cells of this side (default: 25 cells on the long side).",
        ),
        click.option("--seed", type=int, default=0, show_default=True),
        click.option(
            "--fit-split",
            default="none",
            show_default=True,
            help="Learn the models from part of the survey: none | legs (every other leg) | "
            "halves (one half of the lake); the truth uses all of it.",
        ),
        click.option("--lat-column", default=None, help="Latitude column (detected if omitted)."),
        click.option("--lon-column", default=None, help="Longitude column (detected if omitted)."),
    ]
    return apply_options(f, opts)


def scenario_options(f):
    """Options shared by every command that builds a world and a team."""
    opts = [
        # A scenario option, but only for simulations: a model file (fit) keeps the
        # survey's own truth for rehearsals.
        click.option(
            "--mission-day",
            type=float,
            default=0.0,
            show_default=True,
            metavar="SHIFT",
            help="Synthetic only: score against the lake on a mission day, its fields "
            "drifted from the survey's by SHIFT (0 to 5; 0: off); the models are still "
            "learned on the survey.",
        ),
        click.option("--robots-per-sensor", type=int, default=1, show_default=True),
        click.option(
            "--horizon", type=int, default=150, show_default=True, help="T, moves per robot."
        ),
        click.option(
            "--planner",
            default=MissionConfig.planner,
            show_default=True,
            help=f"How the team chooses its moves: {' | '.join(PLANNERS)}.",
        ),
        click.option(
            "--objective",
            default=None,
            help=f"The paper planner's score: {' | '.join(OBJECTIVES)} latent variance "
            "(default total).",
        ),
        click.option(
            "--lookahead-depth",
            type=int,
            default=None,
            metavar="K",
            help="Moves per plan of the lookahead planner (default 2).",
        ),
        click.option(
            "--propagation",
            type=click.Choice(PROPAGATIONS),
            default="quadrature",
            show_default=True,
            help="Push Ẑ's uncertainty through g deterministically, or by sampling (paper).",
        ),
        click.option(
            "--team-update",
            type=click.Choice(TEAM_UPDATES),
            default="simultaneous",
            show_default=True,
            help="Robots choose from one shared belief per step, or one after another.",
        ),
        click.option(
            "--pseudo-errors",
            type=click.Choice(PSEUDO_ERRORS),
            default="place",
            show_default=True,
            help="Where an h_s pseudo-reading's error belongs: its place (shared by "
            "revisits and neighbours) or each visit (the paper read literally).",
        ),
        *budget_options("robot"),
        click.option(
            "--budget-rule",
            type=click.Choice(BUDGET_RULES),
            default="plan",
            show_default=True,
            help="Plan every move within the budget, or plan freely and turn home when it "
            "runs out (the naive rule, to compare with).",
        ),
        *latent_options(),
        *goal_options("team"),
    ]
    return world_options(apply_options(f, opts))


def goal_options(who: str) -> list:
    """``--goal`` and ``--plan-for`` (``who``: who samples, for the help)."""
    return [
        click.option(
            "--goal",
            default="map",
            show_default=True,
            metavar="map|below:VALUE|above:VALUE|max|min",
            help=f"What the {who} samples for: the whole map, where the latent is below or "
            "above VALUE (in its own units), or where it is highest or lowest.",
        ),
        click.option(
            "--plan-for",
            type=click.Choice(PLAN_FOR),
            default="goal",
            show_default=True,
            help="Plan moves for the goal, or as for the map while the goal's metrics are "
            "scored (to compare the two on them).",
        ),
    ]


def discrepancy_option(default: str | None, when: str):
    """``--discrepancy off|survey`` (``when``: what the default is, for the help)."""
    return click.option(
        "--discrepancy",
        type=click.Choice(DISCREPANCIES),
        default=default,
        help=f"Model g's error δ as a spatial GP with the survey's prior, which latent "
        f"readings correct; off: φ̂ = g(Ẑ) ({when}).",
    )


def online_kernels_option(whose: str):
    """``--online-kernels off|map`` (``whose``: whose readings refit them)."""
    return click.option(
        "--online-kernels",
        type=click.Choice(ONLINE_KERNELS),
        default="off",
        show_default=True,
        help=f"Re-estimate each field's mean and kernel from the {whose} readings (MAP, "
        "the survey as the prior) when a calibration test or the buffer calls for it.",
    )


def latent_options() -> list:
    """g's error, direct latent samples and online kernels (simulations)."""
    return [
        click.option(
            "--latent-samples",
            type=int,
            default=0,
            show_default=True,
            metavar="K",
            help="Direct readings of the latent the team may take (0 to the horizon).",
        ),
        click.option(
            "--latent-dwell",
            type=int,
            default=2,
            show_default=True,
            metavar="STEPS",
            help="Steps a latent sample holds its robot in its cell.",
        ),
        click.option(
            "--latent-rule",
            type=click.Choice(LATENT_RULES),
            default="plan",
            show_default=True,
            help="Who places the latent samples: the planner, or a naive rule (random "
            "water cells, or cells filling the water) to compare with.",
        ),
        discrepancy_option(None, "default: with latent samples"),
        online_kernels_option("team's"),
    ]


def budget_options(what: str) -> list:
    """``--budget``, ``--budget-per-robot`` and ``--recover``, for robots (simulations)
    or boats (sessions)."""
    return [
        click.option(
            "--budget",
            default=None,
            metavar="METRES",
            help=f"The distance each {what} may travel; it ends at its recovery point.",
        ),
        click.option(
            "--budget-per-robot",
            default=None,
            metavar="R=METRES,…",
            help=f"Budgets of single {what}s, e.g. 0=800,1=600 (over --budget).",
        ),
        click.option(
            "--recover",
            multiple=True,
            metavar="start|LAT,LON",
            help=f"Where {what}s must end (default start); once for all, or once per {what}.",
        ),
    ]


def split_names(text: str | None) -> tuple[str, ...] | None:
    if text is None:
        return None
    names = tuple(p.strip() for p in text.split(",") if p.strip())
    if not names:
        raise InputError("--observables needs at least one column name")
    return names


def scenario_config(kw: dict[str, Any]) -> ScenarioConfig:
    """The world options (:func:`world_options`) as a ScenarioConfig."""
    return ScenarioConfig(
        data=kw["data"],
        observables=split_names(kw["observables"]),
        latent=kw["latent"],
        grid=parse_grid(kw["grid"]) if kw["grid"] else None,
        cell_size=kw["cell_size"],
        seed=kw["seed"],
        lat_column=kw["lat_column"],
        lon_column=kw["lon_column"],
        fit_split=kw["fit_split"],
        mission_day=kw.get("mission_day", 0.0),  # simulations only (scenario_options)
    )


def mission_configs(kw: dict[str, Any], **mission: Any) -> tuple[ScenarioConfig, MissionConfig]:
    scenario = scenario_config(kw)
    m = MissionConfig(
        horizon=kw["horizon"],
        robots_per_sensor=kw["robots_per_sensor"],
        planner=kw["planner"],
        objective=kw["objective"],
        lookahead_depth=kw["lookahead_depth"],
        propagation=kw["propagation"],
        team_update=kw["team_update"],
        pseudo_errors=kw["pseudo_errors"],
        budget=None if kw["budget"] is None else parse_metres("--budget", kw["budget"]),
        budget_per_robot=(
            parse_budget_per_robot(kw["budget_per_robot"]) if kw["budget_per_robot"] else ()
        ),
        recover=tuple(kw["recover"]),
        budget_rule=kw["budget_rule"],
        latent_samples=kw["latent_samples"],
        latent_dwell=kw["latent_dwell"],
        latent_rule=kw["latent_rule"],
        discrepancy=kw["discrepancy"],
        online_kernels=kw["online_kernels"],
        goal=kw["goal"],
        plan_for=kw["plan_for"],
        **mission,
    )
    return scenario, m


def echo_survey_notes(survey) -> None:
    for reason, count in survey.dropped.items():
        click.echo(f"note: dropped {count} row(s) of {survey.source}: {reason}", err=True)
    for what, count in survey.notes.items():
        click.echo(f"note: {count} row(s) of {survey.source}: {what}", err=True)
    for remark in survey.remarks:
        click.echo(f"note: {survey.source}: {remark}", err=True)


def world_of(scenario: ScenarioConfig):
    from aslap.world.scenario import build_world

    world = build_world(scenario)
    echo_survey_notes(world.survey)
    return world


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="aslap")
def cli() -> None:
    """Adaptive sampling of latent phenomena with heterogeneous robot teams (ASLaP-HR)."""


class Interrupted(Exception):
    """Ctrl-C, with what was kept and how to go on."""


def parse_start(text: str) -> tuple[float, float]:
    """``--start LAT,LON`` in degrees."""
    return parse_lat_lon("--start", text)

"""The field commands: learn a model once (``fit``) and run a session on it
(``session new|step|status|replay``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from aslap.cli.base import (
    budget_options,
    cli,
    discrepancy_option,
    echo_survey_notes,
    goal_options,
    online_kernels_option,
    parse_start,
    scenario_config,
    world_options,
)
from aslap.config import (
    PLANNERS,
    MissionConfig,
    parse_budget_per_robot,
    parse_metres,
)


@cli.command()
@world_options
@click.option(
    "--area",
    type=click.Path(path_type=Path),
    default=None,
    help="The survey area (GeoJSON Polygon/MultiPolygon, or a QGroundControl .plan with a "
    "geoFence) instead of the concave hull of the track; exclusion polygons are never "
    "entered.",
)
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Model folder.")
def fit(area: Path | None, out: Path, **kw: Any) -> None:
    """Learn a model for field sessions from a survey: writes OUT/model.json + arrays."""
    import time

    from aslap.field.model import Model
    from aslap.world.area import read_area

    scenario = scenario_config(kw)
    shape = read_area(area) if area is not None else None
    tic = time.perf_counter()
    from aslap.world.scenario import load_scenario_survey

    survey = load_scenario_survey(scenario)
    echo_survey_notes(survey)
    model = Model.fit(scenario, area=shape, survey=survey)
    path = model.save(out)
    g = model.world.grid
    size = sum(p.stat().st_size for p in out.iterdir() if p.is_file())
    click.echo(
        f"model of {', '.join(model.world.observables)} → {model.world.latent}: "
        f"{g.n_cells} water cells of {g.cell[0]:.3g} m × {g.cell[1]:.3g} m in {model.crs}; "
        f"fitted in {time.perf_counter() - tic:.1f} s; wrote {path} ({size / 1e6:.2f} MB)"
    )


def _session_options(f):
    opts = [
        click.option(
            "--model",
            "model_dir",
            type=click.Path(path_type=Path),
            required=True,
            help="A model folder made by aslap fit.",
        ),
        click.option(
            "--team",
            required=True,
            metavar="SENSOR:K,…",
            help="Robots per sensor, in robot order (e.g. temp_c:1,ph:1).",
        ),
        click.option(
            "--start",
            "starts",
            multiple=True,
            required=True,
            metavar="LAT,LON",
            help="One per robot, in robot order.",
        ),
        click.option(
            "--planner",
            default=MissionConfig.planner,
            show_default=True,
            help=f"{' | '.join(PLANNERS)}.",
        ),
        click.option("--objective", default=None, help="The paper planner's score."),
        click.option("--lookahead-depth", type=int, default=None, metavar="K"),
        click.option(
            "--seed",
            type=int,
            default=0,
            show_default=True,
            help="Seeds the planner's tie-breaking (and a rehearsal's noise).",
        ),
        click.option(
            "--out",
            type=click.Path(path_type=Path),
            required=True,
            help="The session folder (new).",
        ),
        _timezone_option("The zone of reading times written without one, for the whole session"),
        *budget_options("boat"),
        click.option(
            "--reserve",
            default=None,
            metavar="METRES",
            help="Metres kept in hand beyond the way home (default 10 % of the budget).",
        ),
        discrepancy_option("survey", "default: survey; session step --latent-readings"),
        online_kernels_option("boats'"),
        *goal_options("team"),
    ]
    for opt in reversed(opts):
        f = opt(f)
    return f


def _timezone_option(what: str):
    return click.option(
        "--timezone",
        default=None,
        metavar="ZONE",
        help=f"{what} (an IANA name such as America/Toronto, or UTC); without it such "
        "times are refused.",
    )


def _wait_option(f):
    return click.option(
        "--wait",
        type=float,
        default=0.0,
        show_default=True,
        metavar="SECONDS",
        help="How long to wait for another command writing the session to finish.",
    )(f)


def _plan_options(
    team, starts, planner, seed, objective, lookahead_depth, timezone, budgets
) -> dict:
    """The session options as :meth:`Session.create` takes them (``budgets``: the
    budget options' values, by name, ``discrepancy``, ``online_kernels``, ``goal`` and
    ``plan_for``)."""
    budget, per_robot = budgets["budget"], budgets["budget_per_robot"]
    reserve = budgets["reserve"]
    return {
        "team": team,
        "starts": [parse_start(s) for s in starts],
        "planner": planner,
        "seed": seed,
        "objective": objective,
        "lookahead_depth": lookahead_depth,
        "timezone": timezone,
        "budget": None if budget is None else parse_metres("--budget", budget),
        "budget_per_robot": parse_budget_per_robot(per_robot) if per_robot else (),
        "recover": tuple(budgets["recover"]),
        "reserve": None if reserve is None else parse_metres("--reserve", reserve, zero=True),
        "discrepancy": budgets["discrepancy"],
        "online_kernels": budgets["online_kernels"],
        "goal": budgets["goal"],
        "plan_for": budgets["plan_for"],
    }


@cli.group()
def session() -> None:
    """Live field sessions: readings in, waypoints out."""


def _print_waypoints(sess) -> None:
    latent = sess.model.world.latent
    for r in sess.waypoint_table().itertuples():
        click.echo(
            f"robot {r.robot} ({r.sensor}): go to {r.lat:.7f}, {r.lon:.7f} (cell {r.cell}); "
            f"expected gain {r.expected_gain:.4g} ({latent} units², mean over the area)"
        )
    sample = sess.latent_sample()
    if sample is not None:
        click.echo(_latent_line(sample.to_dict()))


def _latent_line(sample: dict) -> str:
    """Where the next latent sample would pay most (:meth:`Session.latent_sample`)."""
    where = "cell" if sample["at"] == "position" else "next waypoint"
    return (
        f"latent: a sample at {sample['lat']:.7f},{sample['lon']:.7f} (boat "
        f"{sample['robot']}'s {where}, cell {sample['cell']}) would cut φ̂'s variance by "
        f"{100 * sample['share']:.3g} % of δ's"
    )


@session.command("new")
@_session_options
def session_new(
    model_dir: Path,
    team: str,
    starts,
    planner,
    objective,
    lookahead_depth,
    seed,
    out: Path,
    timezone: str | None,
    **budgets,
) -> None:
    """Start a session: OUT holds the model, the readings log and the waypoints."""
    from aslap.field.store import new_session

    options = _plan_options(
        team, starts, planner, seed, objective, lookahead_depth, timezone, budgets
    )
    sess = new_session(out, model_dir, **options)
    goal = "" if sess.goal.is_map else f", sampling for goal {sess.goal.text}"
    click.echo(
        f"session with {sess.team.n_robots} robot(s) in {out}{goal}; take readings at the "
        "starts, then run aslap session step"
    )
    _print_waypoints(sess)


@session.command("step")
@click.argument("folder", type=click.Path(path_type=Path))
@click.option(
    "--readings",
    type=click.Path(path_type=Path),
    default=None,
    help="CSV with robot,time,lat,lon,value (time: seconds, epoch ms/µs/ns, or ISO 8601).",
)
@click.option(
    "--latent-readings",
    "latent",
    type=click.Path(path_type=Path),
    multiple=True,
    help="CSV of direct latent readings (a settled probe, a lab sample), the same columns, "
    "value in the latent's units; any time, after the mission too. Repeatable.",
)
@_timezone_option("The zone of this file's times written without one")
@_wait_option
def session_step(
    folder: Path, readings: Path | None, latent: tuple[Path, ...], timezone: str | None, wait: float
) -> None:
    """Take in readings and latent readings, plan, and write next.geojson and
    plans/robot-<i>.plan|.waypoints."""
    from aslap.field.goal import goal_line
    from aslap.field.store import step_session

    sess, report, notes = step_session(
        folder, readings, latent=latent, wait=wait, timezone=timezone
    )
    for n in notes:
        click.echo(f"note: {n}", err=True)
    for n in report.notes():
        click.echo(f"note: {n}", err=True)
    if not report.taken:
        click.echo("note: no new readings; the waypoints stand", err=True)
    for n in sess.notes:
        click.echo(n, err=True)
    took = f"step {sess.steps}: {report.accepted} reading(s) taken, {len(sess.log)} in all"
    if report.latent is not None:
        took += f"; {report.latent.accepted} latent reading(s) taken, {sess.n_latent} in all"
    click.echo(f"{took}; wrote {folder}/next.geojson and {folder}/plans/")
    _print_waypoints(sess)
    if not sess.goal.is_map:
        click.echo(goal_line(sess.goal_now().status()))


@session.command("status")
@click.argument("folder", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def session_status(folder: Path, as_json: bool) -> None:
    """Readings so far, current waypoints, the latent's mean and max sd, and the goal's
    state: a level set's areas confidently in, out and uncertain, or an extreme's
    estimated place, 90 % credible region and value interval (reads the last committed
    step; writes nothing, waits for nobody)."""
    import json

    from aslap.field.goal import goal_line
    from aslap.field.store import open_session

    sess, _ = open_session(folder)
    st = sess.status()
    if as_json:
        click.echo(json.dumps(st, indent=2))
        return
    latent = f", {st['latent_readings']} latent" if st["discrepancy"] == "survey" else ""
    click.echo(
        f"step {st['step']}, {st['readings']} reading(s){latent}; {st['latent']} sd: mean "
        f"{st['latent_sd_mean']:.4g}, max {st['latent_sd_max']:.4g}"
    )
    for r in st["robots"]:
        w = r["waypoint"]
        click.echo(
            f"robot {r['robot']} ({r['sensor']}): {r['readings']} reading(s); next "
            f"{w['lat']:.7f}, {w['lon']:.7f} (cell {w['cell']})" + _budget_text(r.get("budget"))
        )
    if st["latent_sample"] is not None:
        click.echo(_latent_line(st["latent_sample"]))
    line = goal_line(st["goal"])
    if line:
        click.echo(line)


def _budget_text(b: dict | None) -> str:
    """A boat's budget left and way home, for the status lines."""
    if b is None or b["budget_m"] is None:
        return ""
    state = (
        "; home for good" if b["home_for_good"] else "; heading home" if b["heading_home"] else ""
    )
    return (
        f"; budget {b['budget_left_m']:.0f} of {b['budget_m']:.0f} m left, "
        f"{b['home_m']:.0f} m home{state}"
    )


@session.command("recover")
@click.argument("folder", type=click.Path(path_type=Path))
@_wait_option
def session_recover(folder: Path, wait: float) -> None:
    """Rebuild state.json, the checkpoint and every derived file from the readings log
    and session.json (after a lost or damaged state.json)."""
    from aslap.field.store import recover

    sess = recover(folder, wait)
    latent = f" and {sess.n_latent} latent reading(s)" if sess.models_discrepancy else ""
    click.echo(
        f"recovered {folder}: step {sess.steps}, {sess.n_readings} reading(s){latent} from the logs"
    )
    _print_waypoints(sess)


@session.command("replay")
@_session_options
@click.option("--steps", type=int, required=True, help="Steps to rehearse.")
@click.option(
    "--truth",
    type=click.Path(path_type=Path),
    default=None,
    help="A survey CSV to read the truth from (default: the model's survey).",
)
@click.option(
    "--nearest-sample",
    is_flag=True,
    help="Read the survey's nearest real sample instead of truth + noise.",
)
def session_replay(
    model_dir: Path,
    team,
    starts,
    planner,
    objective,
    lookahead_depth,
    seed,
    out: Path,
    timezone: str | None,
    steps: int,
    truth,
    nearest_sample: bool,
    **budgets,
) -> None:
    """Rehearse a session on a world's truth; writes the session and OUT/replay.csv."""
    from aslap.field.replay import replay

    table = replay(
        model_dir,
        out,
        steps=steps,
        truth=truth,
        nearest_sample=nearest_sample,
        **_plan_options(team, starts, planner, seed, objective, lookahead_depth, timezone, budgets),
    )
    click.echo(
        f"rehearsal of {steps} step(s): MSE {table.mse.iloc[0]:.5f} → "
        f"{table.mse.iloc[-1]:.5f}; wrote {out}/replay.csv"
    )

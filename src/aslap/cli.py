"""The ``aslap`` command line: parse options, build configuration, call the library,
report. No modelling logic lives here."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from aslap import __version__
from aslap.config import (
    PROPAGATIONS,
    PSEUDO_ERRORS,
    STARTS,
    TEAM_UPDATES,
    ExperimentConfig,
    MissionConfig,
    ScenarioConfig,
    parse_grid,
    to_dict,
)
from aslap.errors import InputError, NumericalError
from aslap.planning.registry import OBJECTIVES, PLANNERS


def _apply(f, opts):
    for opt in reversed(opts):
        f = opt(f)
    return f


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
    return _apply(f, opts)


def scenario_options(f):
    """Options shared by every command that builds a world and a team."""
    opts = [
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
    ]
    return world_options(_apply(f, opts))


def _split(text: str | None) -> tuple[str, ...] | None:
    if text is None:
        return None
    names = tuple(p.strip() for p in text.split(",") if p.strip())
    if not names:
        raise InputError("--observables needs at least one column name")
    return names


def _scenario(kw: dict[str, Any]) -> ScenarioConfig:
    """The world options (:func:`world_options`) as a ScenarioConfig."""
    return ScenarioConfig(
        data=kw["data"],
        observables=_split(kw["observables"]),
        latent=kw["latent"],
        grid=parse_grid(kw["grid"]) if kw["grid"] else None,
        cell_size=kw["cell_size"],
        seed=kw["seed"],
        lat_column=kw["lat_column"],
        lon_column=kw["lon_column"],
        fit_split=kw["fit_split"],
    )


def _configs(kw: dict[str, Any], **mission: Any) -> tuple[ScenarioConfig, MissionConfig]:
    scenario = _scenario(kw)
    m = MissionConfig(
        horizon=kw["horizon"],
        robots_per_sensor=kw["robots_per_sensor"],
        planner=kw["planner"],
        objective=kw["objective"],
        lookahead_depth=kw["lookahead_depth"],
        propagation=kw["propagation"],
        team_update=kw["team_update"],
        pseudo_errors=kw["pseudo_errors"],
        **mission,
    )
    return scenario, m


def _survey_notes(survey) -> None:
    for reason, count in survey.dropped.items():
        click.echo(f"note: dropped {count} row(s) of {survey.source}: {reason}", err=True)
    for what, count in survey.notes.items():
        click.echo(f"note: {count} row(s) of {survey.source}: {what}", err=True)
    for remark in survey.remarks:
        click.echo(f"note: {survey.source}: {remark}", err=True)


def _world(scenario: ScenarioConfig):
    from aslap.world.scenario import build_world

    world = build_world(scenario)
    _survey_notes(world.survey)
    return world


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="aslap")
def cli() -> None:
    """Adaptive sampling of latent phenomena with heterogeneous robot teams (ASLaP-HR)."""


@cli.command()
@scenario_options
@click.option(
    "--start",
    type=click.Choice(STARTS),
    default="center",
    show_default=True,
    help="Every robot starts at the central cell, or at seeded random cells.",
)
@click.option("--no-correlation", is_flag=True, help="Omit h_s (condition independent).")
@click.option(
    "--animate", is_flag=True, help="Also write OUT/mission.gif: the team and the belief over time."
)
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output folder.")
def simulate(start: str, no_correlation: bool, animate: bool, out: Path, **kw: Any) -> None:
    """One mission: writes OUT/mission.json, OUT/mission.png and OUT/maps/ (GeoTIFF
    rasters of the final belief, tracks and samples as GeoJSON, belief.nc per step), and
    with --animate OUT/mission.gif."""
    import numpy as np

    from aslap.eval.plots import animate_mission, plot_mission
    from aslap.io import atomic_write, prepare_out_dir, write_json
    from aslap.sim.experiment import trial_rng, trial_starts
    from aslap.sim.mission import run_mission, team_sensors

    scenario, mission = _configs(kw, correlation=not no_correlation)
    prepare_out_dir(out)
    world = _world(scenario)
    N = len(team_sensors(world.n_sensors, mission.robots_per_sensor))
    if start == "center":
        starts = np.full(N, world.grid.center_cell(), dtype=np.int64)
    else:
        starts = trial_starts(world.grid.n_cells, N, 1, scenario.seed)[0]
    result = run_mission(world, mission, starts, trial_rng(scenario.seed, 0), record=True)
    g = world.grid
    robots = [
        {
            "robot": r,
            "sensor": world.observables[s],
            "cells": result.paths[:, r].tolist(),
            "rowcol": g.rowcol[result.paths[:, r]].tolist(),
            "xy_m": g.centres[result.paths[:, r]].tolist(),
        }
        for r, s in enumerate(result.sensors)
    ]
    doc = {
        "aslap_version": __version__,
        "config": {"scenario": to_dict(scenario), "mission": to_dict(mission), "start": start},
        "world": world.describe(),
        "condition": result.condition,
        "oracle_floor": world.oracle_floor(),
        "robots": robots,
        "mse": result.mse.tolist(),
    }
    title = (
        f"{result.condition}, T={mission.horizon}, {', '.join(world.observables)} → {world.latent}"
    )
    atomic_write(out / "mission.png", lambda p: plot_mission(world, result, p, title))
    from aslap.gis import write_mission_maps

    write_mission_maps(out / "maps", world, result)
    wrote = [f"{out}/mission.json", f"{out}/mission.png", f"{out}/maps/"]
    if animate:
        atomic_write(out / "mission.gif", lambda p: animate_mission(world, result, p, title))
        wrote.append(f"{out}/mission.gif")
    write_json(out / "mission.json", doc)
    click.echo(
        f"{result.condition}: MSE {result.mse[0]:.5f} at step 0 → {result.mse[-1]:.5f} at step "
        f"{mission.horizon} (oracle floor {doc['oracle_floor']:.5f}); wrote {', '.join(wrote)}"
    )


@cli.command()
@scenario_options
@click.option("--trials", type=int, default=200, show_default=True, help="Random-start trials.")
@click.option(
    "--config",
    "config_file",
    type=click.Path(path_type=Path),
    default=None,
    help="A sweep file (TOML): settings and lists to sweep over, instead of the options.",
)
@click.option("--workers", type=int, default=0, show_default=True, help="Processes (0: all cores).")
@click.option(
    "--scheduler",
    default=None,
    metavar="tcp://HOST:PORT",
    help="Run the units on this Dask distributed scheduler instead of local processes.",
)
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output folder.")
@click.pass_context
def experiment(
    ctx: click.Context,
    trials: int,
    config_file: Path | None,
    workers: int,
    scheduler: str | None,
    out: Path,
    **kw: Any,
) -> None:
    """Both conditions over many trials, for one setting or a sweep of them.

    Writes OUT/manifest.json, one file per finished (setting, trial) unit under
    OUT/units/, and at the end OUT/results.parquet plus OUT/mse.csv, OUT/summary.json and
    OUT/mse.png (one setting) or the same three in OUT/<setting>/ for each setting of a
    sweep. Run again on the same folder, it computes only the units not yet finished.
    """
    from aslap.io import prepare_out_dir
    from aslap.sweep import load_sweep, make_setting, run_sweep

    if config_file is not None:
        given = [
            "--" + name.replace("_", "-")
            for name in ("trials", *kw)
            if ctx.get_parameter_source(name) == click.core.ParameterSource.COMMANDLINE
        ]
        if given:
            raise InputError(
                f"--config and setting options together: {', '.join(given)}; put them in the file"
            )
        settings = load_sweep(config_file)
    else:
        scenario, mission = _configs(kw)
        config = ExperimentConfig(scenario=scenario, mission=mission, trials=trials)
        settings = [make_setting(config)]
    ExperimentConfig(workers=workers)  # validates --workers
    prepare_out_dir(out)
    worlds = {}
    if config_file is None:
        import json

        worlds[json.dumps(to_dict(settings[0].config.scenario), sort_keys=True)] = _world(
            settings[0].config.scenario
        )
    try:
        result = run_sweep(
            settings,
            out,
            workers=workers,
            scheduler=scheduler,
            progress=sys.stderr.isatty(),
            worlds=worlds,
        )
    except KeyboardInterrupt:
        kept = sum(1 for _ in (out / "units").glob("*/trial-*.json"))
        total = sum(s.config.trials for s in settings)
        raise Interrupted(
            f"interrupted: {kept} of {total} unit(s) are kept in {out}/units; run the same "
            "command again to resume from there"
        ) from None
    _write_sweep_outputs(result, out, worlds)
    if result.failures:
        click.echo(
            f"error: {len(result.failures)} unit(s) failed; the others were written; see "
            f"{out}/failures.json",
            err=True,
        )
        ctx.exit(1)


def _write_sweep_outputs(result, out: Path, worlds: dict) -> None:
    """results.parquet, summary.json, and per setting the mse.csv / summary.json / mse.png
    contract (in OUT itself for a single setting), and the maps of a representative
    trial (OUT/maps/ or OUT/maps/<setting>/)."""
    import json

    from aslap.eval.plots import plot_mse
    from aslap.gis import write_experiment_maps
    from aslap.io import atomic_write, write_json
    from aslap.world.scenario import build_world

    atomic_write(out / "results.parquet", lambda p: result.mse.to_parquet(p, index=False))
    write_json(out / "failures.json", result.failures)
    single = len(result.settings) == 1
    overview = []
    for s in result.settings:
        folder = out if single else out / s.name
        folder.mkdir(exist_ok=True)
        rows = result.mse[result.mse.setting == s.key]
        summary = {"aslap_version": __version__, **result.summaries[s.key], "setting": s.name}
        summary["runtime_s"] = result.runtime_s
        if summary["trials_done"]:
            sid = json.dumps(to_dict(s.config.scenario), sort_keys=True)
            if sid not in worlds:
                worlds[sid] = build_world(s.config.scenario)
            maps = out / "maps" if single else out / "maps" / s.name
            summary["maps"] = write_experiment_maps(maps, worlds[sid], s.config)
            summary["maps"]["folder"] = str(maps.relative_to(out))
        for name, cols in (("mse.csv", ["mse"]), ("calibration.csv", ["coverage95", "z2"])):
            df = rows[["condition", "trial", "step", *cols]]
            atomic_write(
                folder / name, lambda p, d=df: d.to_csv(p, index=False, float_format="%.10g")
            )
        title = f"{s.name}, {summary['trials_done']} trials"
        if summary["trials_done"]:
            atomic_write(folder / "mse.png", lambda p, sm=summary, t=title: plot_mse(sm, p, t))
        write_json(folder / "summary.json", summary)
        overview.append((s, summary))
        T = s.config.mission.horizon
        steps = [t for t in (0, 10, 25, 50, 100, 150) if t <= T]
        click.echo(
            f"{s.name}: median MSE at steps {steps} (oracle floor {summary['oracle_floor']:.5f}):"
        )
        for cond in s.config.conditions:
            if cond in summary:
                med, cov = summary[cond]["median"], summary[cond]["coverage95_median"]
                click.echo(
                    f"  {cond:12s} "
                    + "  ".join(f"{med[t]:.5f}" for t in steps)
                    + "   95 % coverage "
                    + " ".join(f"{cov[t]:.2f}" for t in steps)
                )
    if not single:
        write_json(
            out / "summary.json",
            {
                "aslap_version": __version__,
                "settings": [
                    {"name": s.name, "key": s.key, "params": s.params, "summary": sm}
                    for s, sm in overview
                ],
            },
        )
    click.echo(
        f"{result.computed} unit(s) computed, {result.skipped} already done, "
        f"{len(result.failures)} failed, in {result.runtime_s:.1f} s; wrote {out}"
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

    from aslap.field.area import read_area
    from aslap.field.model import Model

    scenario = _scenario(kw)
    shape = read_area(area) if area is not None else None
    tic = time.perf_counter()
    from aslap.world.scenario import load_scenario_survey

    survey = load_scenario_survey(scenario)
    _survey_notes(survey)
    model = Model.fit(scenario, area=shape, survey=survey)
    path = model.save(out)
    g = model.world.grid
    size = sum(p.stat().st_size for p in out.iterdir() if p.is_file())
    click.echo(
        f"model of {', '.join(model.world.observables)} → {model.world.latent}: "
        f"{g.n_cells} water cells of {g.cell[0]:.3g} m × {g.cell[1]:.3g} m in {model.crs}; "
        f"fitted in {time.perf_counter() - tic:.1f} s; wrote {path} ({size / 1e6:.2f} MB)"
    )


def _parse_start(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        lat, lon = (float(p) for p in parts)
    except ValueError:
        raise InputError(
            f"--start must be LAT,LON in degrees (e.g. 45.54,-73.15), got {text!r}"
        ) from None
    if not (abs(lat) <= 90 and abs(lon) <= 180):
        raise InputError(f"--start {text}: latitude must be within ±90° and longitude ±180°")
    return lat, lon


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
    ]
    for opt in reversed(opts):
        f = opt(f)
    return f


def _plan_options(team, starts, planner, seed, objective, lookahead_depth) -> dict:
    """The session options as :meth:`Session.create` takes them."""
    return {
        "team": team,
        "starts": [_parse_start(s) for s in starts],
        "planner": planner,
        "seed": seed,
        "objective": objective,
        "lookahead_depth": lookahead_depth,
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


@session.command("new")
@_session_options
def session_new(
    model_dir: Path, team: str, starts, planner, objective, lookahead_depth, seed, out: Path
) -> None:
    """Start a session: OUT holds the model, the readings log and the waypoints."""
    from aslap.field.store import new_session

    sess = new_session(
        out, model_dir, **_plan_options(team, starts, planner, seed, objective, lookahead_depth)
    )
    click.echo(
        f"session with {sess.team.n_robots} robot(s) in {out}; take readings at the "
        "starts, then run aslap session step"
    )
    _print_waypoints(sess)


@session.command("step")
@click.argument("folder", type=click.Path(path_type=Path))
@click.option(
    "--readings",
    type=click.Path(path_type=Path),
    required=True,
    help="CSV with robot,time,lat,lon,value (time: seconds or ISO 8601).",
)
def session_step(folder: Path, readings: Path) -> None:
    """Take in readings, plan, and write next.geojson and plans/robot-<i>.plan|.waypoints."""
    from aslap.field.store import step_session

    sess, report, notes = step_session(folder, readings)
    for n in notes:
        click.echo(f"note: {readings}: {n}", err=True)
    for n in report.notes():
        click.echo(f"note: {n}", err=True)
    if not report.accepted:
        click.echo("note: no new readings; the waypoints stand", err=True)
    click.echo(
        f"step {sess.steps}: {report.accepted} reading(s) taken, "
        f"{len(sess.log)} in all; wrote {folder}/next.geojson and {folder}/plans/"
    )
    _print_waypoints(sess)


@session.command("status")
@click.argument("folder", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def session_status(folder: Path, as_json: bool) -> None:
    """Readings so far, current waypoints, and the latent's mean and max sd."""
    import json

    from aslap.field.store import open_session

    sess, _ = open_session(folder)
    from aslap.gis import write_session_maps

    write_session_maps(folder / "maps", sess)
    st = sess.status()
    if as_json:
        click.echo(json.dumps(st, indent=2))
        return
    click.echo(
        f"step {st['step']}, {st['readings']} reading(s); {st['latent']} sd: mean "
        f"{st['latent_sd_mean']:.4g}, max {st['latent_sd_max']:.4g}"
    )
    for r in st["robots"]:
        w = r["waypoint"]
        click.echo(
            f"robot {r['robot']} ({r['sensor']}): {r['readings']} reading(s); next "
            f"{w['lat']:.7f}, {w['lon']:.7f} (cell {w['cell']})"
        )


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
    steps: int,
    truth,
    nearest_sample: bool,
) -> None:
    """Rehearse a session on a world's truth; writes the session and OUT/replay.csv."""
    from aslap.field.replay import replay

    table = replay(
        model_dir,
        out,
        steps=steps,
        truth=truth,
        nearest_sample=nearest_sample,
        **_plan_options(team, starts, planner, seed, objective, lookahead_depth),
    )
    click.echo(
        f"rehearsal of {steps} step(s): MSE {table.mse.iloc[0]:.5f} → "
        f"{table.mse.iloc[-1]:.5f}; wrote {out}/replay.csv"
    )


@cli.command()
@click.argument("folder", type=click.Path(path_type=Path))
@click.option(
    "--maps",
    type=click.Choice(["auto", "require", "none"]),
    default="auto",
    show_default=True,
    help="Each setting's map where the run has one (auto), an error unless every setting "
    "has one (require), or no maps: a smaller file (none).",
)
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=None,
    help="Where to write the report (default FOLDER/report.html).",
)
def report(folder: Path, maps: str, out: Path | None) -> None:
    """One self-contained HTML report (no request leaves the file) of an experiment, a
    sweep or a field session in FOLDER: error curves with bands and the oracle floor,
    calibration, distinct cells, each setting's map with a step slider, the configuration
    and the world; or a session's live map, tracks, readings and next waypoints."""
    import time

    from aslap.eval.report import write_report

    t0 = time.perf_counter()
    path = write_report(folder, out, maps)
    size = path.stat().st_size / 1e6
    click.echo(f"wrote {path} ({size:.1f} MB, {time.perf_counter() - t0:.1f} s)")


@cli.group()
def data() -> None:
    """Public datasets (downloaded into a user cache, never shipped)."""


@data.command("fetch")
@click.argument("name")
@click.option("--url", default=None, help="A mirror serving the same file (hash still checked).")
@click.option("--force", is_flag=True, help="Download again even if cached.")
def data_fetch(name: str, url: str | None, force: bool) -> None:
    """Download dataset NAME (lac-hertel) into the cache and verify its SHA-256."""
    from aslap.data.fetch import fetch

    path = fetch(name, url=url, force=force)
    click.echo(f"{name}: {path}")


class Interrupted(Exception):
    """Ctrl-C, with what was kept and how to go on."""


def main(argv: list[str] | None = None) -> int:
    """Entry point: every failure becomes one ``error:`` line and an exit status."""
    try:
        rv = cli.main(args=argv, prog_name="aslap", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except Interrupted as exc:
        click.echo(str(exc), err=True)
        return 130
    except click.exceptions.Abort:
        click.echo("error: aborted", err=True)
        return 130
    except click.ClickException as exc:
        msg = " ".join(exc.format_message().split())
        click.echo(f"error: {msg}", err=True)
        return 2
    except InputError as exc:
        click.echo(f"error: {exc}", err=True)
        return 2
    except NumericalError as exc:
        click.echo(f"error: numerical failure: {exc}", err=True)
        return 1
    except KeyboardInterrupt:
        click.echo("error: interrupted", err=True)
        return 130
    return rv if isinstance(rv, int) else 0


def console_main() -> None:
    sys.exit(main())

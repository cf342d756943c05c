"""The simulation commands: one mission (``simulate``) and many (``experiment``, one
setting or a sweep)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from aslap.cli.base import (
    Interrupted,
    cli,
    mission_configs,
    scenario_options,
    world_of,
)
from aslap.config import (
    STARTS,
    ExperimentConfig,
    to_dict,
)
from aslap.errors import InputError
from aslap.version import __version__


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
    with --animate OUT/mission.gif. With --goal, also the goal's maps of the final
    belief in OUT/maps/ (a level set's p raster and regions.geojson, an extreme's
    extreme.geojson and p-extreme.tif), its metrics at every step and its final areas or
    estimate in mission.json, and its p (or argmax probability) beside the belief in
    mission.png.

    The maps come first (staged beside OUT/maps and swapped in whole) and mission.json
    last, so a failure part way leaves the run before in place, or at worst new
    figures beside the old mission.json."""
    import numpy as np

    from aslap.eval.plots import animate_mission, plot_mission
    from aslap.io import atomic_write, prepare_out_dir, write_json
    from aslap.sim.mission import check_team, run_mission, team_sensors
    from aslap.sim.streams import trial_rng, trial_starts

    scenario, mission = mission_configs(kw, correlation=not no_correlation)
    world = world_of(scenario)
    N = len(team_sensors(world.n_sensors, mission.robots_per_sensor))
    if start == "center":
        starts = np.full(N, world.grid.center_cell(), dtype=np.int64)
    else:
        starts = trial_starts(world.grid.n_cells, N, 1, scenario.seed)[0]
    check_team(world, mission, starts[None, :])  # before anything is written
    prepare_out_dir(out)
    result = run_mission(world, mission, starts, trial_rng(scenario.seed, 0), record=True)
    g = world.grid
    robots = [
        {
            "robot": r,
            "sensor": world.observables[s],
            "cells": result.paths[:, r].tolist(),
            "rowcol": g.rowcol[result.paths[:, r]].tolist(),
            "xy_m": g.centres[result.paths[:, r]].tolist(),
            "distance_m": float(result.distance[-1, r]),
        }
        | (
            {}
            if result.budget is None
            else {
                "budget_m": float(result.budget[r]) if np.isfinite(result.budget[r]) else None,
                "recovery_cell": int(result.home[r]),
                "ended_home": bool(result.ended_home[r]),
            }
        )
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
    if mission.latent_samples:  # where and when the latent samples were taken
        doc["latent_samples"] = [
            {"step": t, "robot": r, "cell": c, "xy_m": g.centres[c].tolist()}
            for t, r, c in result.latent_samples
        ]
    if result.refits:
        doc["refits"] = list(result.refits)
    title = (
        f"{result.condition}, T={mission.horizon}, {', '.join(world.observables)} → {world.latent}"
    )
    from aslap.gis import goal_estimate, write_mission_maps
    from aslap.planning.goals import Goal
    from aslap.sim.extreme import mission_extreme

    goal = Goal.of(mission)
    extreme = None
    if not goal.is_map:
        mean, var = result.history["mean"][-1], result.history["var"][-1]
        if goal.is_extreme:
            extreme = mission_extreme(world, mission, result, goal, scenario.seed)
        doc["goal"] = goal_estimate(world, goal, mean, var, extreme) | {
            "plan_for": mission.plan_for,
            "metrics": {k: v.tolist() for k, v in result.goal.items()},
        }
        if result.reliability:  # per step kept, per bin of p: cells, Σ p, cells in the set
            doc["goal"]["reliability"] = {
                str(t): {
                    "cells": r[:, 0].tolist(),
                    "sum_p": r[:, 1].tolist(),
                    "events": r[:, 2].tolist(),
                }
                for t, r in result.reliability.items()
            }
    write_mission_maps(out / "maps", world, result, goal, extreme)
    atomic_write(
        out / "mission.png", lambda p: plot_mission(world, result, p, title, goal, extreme)
    )
    wrote = [f"{out}/mission.json", f"{out}/mission.png", f"{out}/maps/"]
    if animate:
        atomic_write(out / "mission.gif", lambda p: animate_mission(world, result, p, title))
        wrote.append(f"{out}/mission.gif")
    write_json(out / "mission.json", doc)
    if result.budget is not None:
        home = int(result.ended_home.sum())
        click.echo(
            f"budgets: {home} of {len(result.budget)} robot(s) ended on their recovery cells, "
            "after " + " / ".join(f"{d:.0f}" for d in result.distance[-1]) + " m"
        )
    if "goal" in doc:
        click.echo(_goal_line(doc["goal"], result, mission.horizon))
    click.echo(
        f"{result.condition}: MSE {result.mse[0]:.5f} at step 0 → {result.mse[-1]:.5f} at step "
        f"{mission.horizon} (oracle floor {doc['oracle_floor']:.5f}); wrote {', '.join(wrote)}"
    )


def _goal_line(est: dict, result, horizon: int) -> str:
    """simulate's goal line: the final areas or estimate, and how far off it is."""
    from aslap.gis import describe_estimate

    if "regions" in est:
        wrong = f"{result.goal['misclassified_share'][-1]:.1%} of cells misclassified"
    else:
        wrong = f"{result.goal['location_error_m'][-1]:.0f} m from the true place"
    return f"goal {est['goal']} at step {horizon}: {describe_estimate(est)}; {wrong}"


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
    from aslap.sweep import load_sweep, make_setting, run_sweep, scenario_id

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
        scenario, mission = mission_configs(kw)
        config = ExperimentConfig(scenario=scenario, mission=mission, trials=trials)
        settings = [make_setting(config)]
    ExperimentConfig(workers=workers)  # validates --workers
    worlds = {}  # run_sweep makes OUT once every world is built and every setting checked
    if config_file is None:
        worlds[scenario_id(settings[0])] = world_of(settings[0].config.scenario)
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
    from dataclasses import replace

    from aslap.eval.plots import plot_mse
    from aslap.gis import describe_estimate, write_experiment_maps
    from aslap.io import atomic_write, write_json
    from aslap.planning.goals import Goal
    from aslap.sim.experiment import representative_missions
    from aslap.sim.extreme import mission_extreme
    from aslap.sweep import scenario_id
    from aslap.world.metrics import EXTREME_METRICS, LEVEL_METRICS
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
            sid = scenario_id(s)
            if sid not in worlds:
                worlds[sid] = build_world(s.config.scenario)
            maps = out / "maps" if single else out / "maps" / s.name
            trial, missions = representative_missions(worlds[sid], s.config)
            goal = Goal.of(s.config.mission)
            extremes, seed = {}, s.config.scenario.seed
            for cond, res in missions.items() if goal.is_extreme else ():
                cfg = replace(s.config.mission, correlation=cond == "correlation")
                extremes[cond] = mission_extreme(worlds[sid], cfg, res, goal, seed)
            summary["maps"] = write_experiment_maps(
                maps, worlds[sid], trial, missions, out, goal, extremes
            )
        mse_cols = ["mse", "distance_m"] if "distance_m" in rows else ["mse"]
        tables = [("mse.csv", mse_cols), ("calibration.csv", ["coverage95", "z2"])]
        # A sweep's frame has every goal's columns; a setting keeps its own goal's.
        metrics = (*LEVEL_METRICS, *EXTREME_METRICS)
        goal_cols = [c for c in metrics if c in rows and rows[c].notna().any()]
        if goal_cols:
            tables.append(("goal.csv", goal_cols))
        for name, cols in tables:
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
                if "goal" in summary[cond]:
                    gs = summary[cond]["goal"]
                    click.echo(
                        f"  {'':12s} {s.config.mission.goal}: median "
                        + ", ".join(
                            f"{k} " + " ".join(f"{gs[k]['median'][t]:.4g}" for t in steps)
                            for k in goal_cols
                        )
                    )
                    est = summary.get("maps", {}).get("goal", {}).get(cond)
                    if est is not None:
                        trial = summary["maps"]["trial"]
                        click.echo(f"  {'':12s} maps of trial {trial}: {describe_estimate(est)}")
                if "budget" in summary[cond]:
                    bud = summary[cond]["budget"]
                    click.echo(
                        f"  {'':12s} at mission end: median MSE {bud['mse_at_end']['median']:.5f}"
                        f", {bud['ended_home_share']:.0%} of robots on their recovery cells, "
                        "median distance "
                        + " / ".join(f"{d:.0f}" for d in bud["robot_distance_median"])
                        + " m"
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

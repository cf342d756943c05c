"""Maps of simulated missions and experiments: the belief's rasters, tracks, samples
and NetCDF (:mod:`aslap.gis.formats`) and a goal's maps (:mod:`aslap.gis.goals`), staged
beside their folder and swapped in whole."""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from aslap.gis.formats import (
    Layer,
    physical_history,
    samples_geojson,
    tracks_geojson,
    write_geojson,
    write_netcdf,
    write_rasters,
)
from aslap.gis.goals import goal_estimate, write_goal_outputs
from aslap.io import current_umask
from aslap.planning.goals import Goal

Array = NDArray[np.float64]


def _staged(folder: Path) -> re.Pattern:
    return re.compile(rf"\.{re.escape(folder.name)}\.(new|old)-[A-Za-z0-9_]{{8}}")


def replace_folder(folder: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(stage)`` on a new folder beside ``folder``, then put it in
    ``folder``'s place: if ``write`` fails, ``folder`` keeps what it held (the maps of
    the run before) and the stage is removed. The swap is two renames; a crash between
    them leaves ``folder`` missing and both copies beside it as ``.<name>.old-…`` and
    ``.<name>.new-…``, which the next call removes."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    for p in folder.parent.iterdir():  # left by a call killed part way
        if p.is_dir() and not p.is_symlink() and _staged(folder).fullmatch(p.name):
            shutil.rmtree(p)
    stage = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}.new-"))
    try:
        os.chmod(stage, 0o777 & ~current_umask())  # as mkdir would, not mkdtemp's 0700
        write(stage)
        if folder.exists():
            old = folder.parent / f".{folder.name}.old-{stage.name[-8:]}"
            os.replace(folder, old)
            try:
                os.replace(stage, folder)
            except BaseException:
                os.replace(old, folder)
                raise
            shutil.rmtree(old)
        else:
            os.replace(stage, folder)
    finally:
        if stage.exists():
            shutil.rmtree(stage)


def write_mission_maps(
    folder: Path, world, result, goal: Goal | None = None, extreme: dict | None = None
) -> list[Path]:
    """Every map of one simulated mission (``result`` run with ``record=True``) under
    ``folder``: the final belief's rasters, the tracks, the readings, and belief.nc;
    with a ``goal`` (not the map) its maps of the final belief too
    (:func:`write_goal_outputs`, ``extreme`` its argmax summary). They are written
    beside it and replace the folder whole (:func:`replace_folder`), so a failure
    leaves the maps of the run before as they were."""
    if result.history is None:
        raise ValueError("the mission was run without record=True")
    folder = Path(folder)
    written: list[Path] = []

    def write(stage: Path) -> None:
        written.extend(_write_mission_maps(stage, world, result))
        if goal is not None:
            h = result.history
            written.extend(
                write_goal_outputs(stage, world, goal, h["mean"][-1], h["var"][-1], extreme)
            )

    replace_folder(folder, write)
    return [folder / p.name for p in written]


def _write_mission_maps(folder: Path, world, result) -> list[Path]:
    g, crs, h = world.grid, world.survey.crs, result.history
    sc = world.scalers
    layers = [
        Layer(
            world.latent,
            sc[world.latent].inverse(h["mean"][-1]),
            np.sqrt(sc[world.latent].inverse_variance(h["var"][-1])),
        )
    ] + [
        Layer(
            name,
            sc[name].inverse(h["zmean"][-1, s]),
            np.sqrt(sc[name].inverse_variance(h["zvar"][-1, s])),
        )
        for s, name in enumerate(world.observables)
    ]
    paths = write_rasters(folder, g, crs, layers)
    names = [world.observables[k] for k in result.sensors]
    write_geojson(folder / "tracks.geojson", tracks_geojson(g, crs, result.paths, names))
    T1, N = result.paths.shape
    cells = result.paths.reshape(-1)
    robots = np.tile(np.arange(N), T1)
    steps = np.repeat(np.arange(T1), N)
    values = [
        float(sc[names[r]].inverse(v))
        for r, v in zip(robots, result.readings.reshape(-1), strict=True)
    ]
    props = [
        {"robot": int(r), "sensor": names[r], "value": v, "step": int(t), "time": float(t)}
        for r, v, t in zip(robots, values, steps, strict=True)
    ]
    write_geojson(folder / "samples.geojson", samples_geojson(crs, g.centres[cells], props))
    history = physical_history(world, h)
    truth = {world.latent: sc[world.latent].inverse(world.latent_truth)} | {
        name: sc[name].inverse(world.truth[:, s]) for s, name in enumerate(world.observables)
    }
    robots = (g.centres[result.paths], names)
    write_netcdf(folder / "belief.nc", g, crs, np.arange(T1), history, truth, robots)
    return [*paths, folder / "tracks.geojson", folder / "samples.geojson", folder / "belief.nc"]


def write_experiment_maps(
    folder: Path,
    world,
    trial: int,
    results: dict,
    root: Path | None = None,
    goal: Goal | None = None,
    extremes: dict | None = None,
) -> dict:
    """Maps of an experiment setting's representative trial (its missions, recorded, by
    condition: :func:`aslap.sim.experiment.representative_missions`), each condition
    under ``folder/<condition>/``, with the ``goal``'s maps (:func:`write_goal_outputs`;
    ``extremes``: condition → its argmax summary) where it is not the map.

    Returns what summary.json records of them: the trial, the conditions, and
    ``folder`` relative to ``root`` (the experiment's folder; by default ``folder``'s
    parent), in ``/`` form (``maps``, ``maps/<setting>``); with a goal also ``goal``,
    condition → :func:`goal_estimate` of its final belief."""
    goal = None if goal is None or goal.is_map else goal
    estimates = {}
    for cond, result in results.items():
        extreme = (extremes or {}).get(cond)
        write_mission_maps(folder / cond, world, result, goal, extreme)
        if goal is not None:
            h = result.history
            estimates[cond] = goal_estimate(world, goal, h["mean"][-1], h["var"][-1], extreme)
    folder = Path(folder)
    rel = folder.name if root is None else folder.resolve().relative_to(Path(root).resolve())
    out = {"trial": trial, "conditions": list(results), "folder": Path(rel).as_posix()}
    return out | ({"goal": estimates} if goal is not None else {})

"""A field session's maps, at a cost per step that does not grow with the hours.

Under ``SESSION_DIR/maps/`` (formats in :mod:`aslap.gis`):

- the current belief's rasters, rewritten every step (their size is the grid's);
- ``tracks.geojson``: each robot's track from its start through its fixes, one vertex
  per cell entered (the first fix there), so it grows with the moves, not the readings;
- ``samples.geojson``: one Point per reading, one feature per line. A step appends its
  readings (the file is copied with the new lines and renamed into place, so a reader
  never sees half a file); each feature carries its ``reading`` index, so a file that
  fell behind (a step killed before its maps) is rewritten whole;
- ``latent-samples.geojson`` (a session that models g's error δ): one Point per latent
  reading, rewritten whole every step (they are few);
- a goal's maps other than the map's (``session new --goal``;
  :func:`~aslap.gis.write_goal_outputs`), rewritten every step: a level set's
  ``p-below-<VALUE>.tif`` (or ``p-above-…``) and ``regions.geojson``, an extreme's
  ``extreme.geojson`` and ``p-extreme.tif`` (the probability that each cell holds it,
  from the draws :class:`~aslap.field.goal.SessionGoal` makes);
- ``belief.nc``: the belief each plan was made on, every step up to the latest multiple
  of :data:`NETCDF_EVERY` (every step while the session is younger than that); it is
  rewritten only when that changes, so its cost is spread over that many steps. What it
  holds depends on the committed state alone, so a recovered session writes the same
  file.

The latent's rasters and belief.nc are φ̂ as it is mapped: with δ, corrected by the
latent readings (:meth:`~aslap.belief.team.TeamBelief.mapped`).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from aslap.gis import (
    Layer,
    physical_history,
    write_geojson,
    write_goal_outputs,
    write_netcdf,
    write_rasters,
)
from aslap.io import atomic_write

NETCDF_EVERY = 10
SAMPLES = "samples.geojson"
LATENT_SAMPLES = "latent-samples.geojson"
_HEAD = '{"type": "FeatureCollection", "features": [\n'
_TAIL = "\n]}\n"


def netcdf_steps(steps: int) -> int:
    """How many planned steps ``belief.nc`` holds once ``steps`` have been planned."""
    return steps if steps < NETCDF_EVERY else steps - steps % NETCDF_EVERY


def write_session_maps(folder: Path, session, full: bool = False, since: int | None = None) -> None:
    """The maps of ``session`` under ``folder`` (see the module notes); ``full``:
    rewrite the appended and the every-few-steps files too; ``since``: the step of the
    last maps written, where that was not the step before (maps refreshed every few
    seconds, by ``aslap fly``)."""
    folder.mkdir(parents=True, exist_ok=True)
    world = session.model.world
    g, crs, sc = world.grid, world.survey.crs, world.scalers
    zmean, zvar = session.belief.zmean()[0], session.belief.zvar()[0]
    lmean, lsd = session.latent()
    layers = [Layer(world.latent, lmean, lsd)] + [
        Layer(name, sc[name].inverse(zmean[s]), np.sqrt(sc[name].inverse_variance(zvar[s])))
        for s, name in enumerate(world.observables)
    ]
    write_rasters(folder, g, crs, layers)
    if not session.goal.is_map:
        now = session.goal_now()
        write_goal_outputs(folder, world, now.goal, now.mean, now.var, now.extreme)
    log = session.log
    names = [session.robot_sensor(r) for r in range(session.team.n_robots)]
    feats = []
    for (r, name), track in zip(enumerate(names), session.tracks(), strict=True):
        # one vertex per cell entered: the track grows with the moves, not the readings
        path = track["cell"]
        entered = np.r_[True, path[1:] != path[:-1]]
        lon, lat = track["lon"][entered], track["lat"][entered]
        coords = np.c_[lon, lat] if len(lon) > 1 else np.c_[[lon[0]] * 2, [lat[0]] * 2]
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": coords.tolist()},
                "properties": {"robot": r, "sensor": name},
            }
        )
    write_geojson(folder / "tracks.geojson", {"type": "FeatureCollection", "features": feats})
    _write_samples(folder / SAMPLES, log, names, full)
    if session.models_discrepancy:
        write_geojson(folder / LATENT_SAMPLES, _latent_samples(session))
    steps = session.steps
    since = steps - 1 if since is None else since
    if full or netcdf_steps(steps) != netcdf_steps(since):
        _write_belief(folder / "belief.nc", session, netcdf_steps(steps))


def _sample_lines(log, names: list[str], start: int) -> list[str]:
    part = log.iloc[start:]
    return [
        json.dumps(
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": [lon, lat]},
                "properties": {
                    "reading": start + i,
                    "robot": r,
                    "sensor": names[r],
                    "value": v,
                    "step": s,
                    "time": t,
                },
            },
            ensure_ascii=False,
            allow_nan=False,
        )
        for i, (lon, lat, r, v, s, t) in enumerate(
            zip(
                part["lon"].tolist(),
                part["lat"].tolist(),
                part["robot"].tolist(),
                part["value"].tolist(),
                part["step"].tolist(),
                part["time"].tolist(),
                strict=True,
            )
        )
    ]


def _latent_samples(session) -> dict:
    """One Point per latent reading: its index, robot, value (physical units), cell,
    step and time."""
    log = session.latent_log
    latent = session.model.world.latent
    cols = ("lon", "lat", "robot", "value", "cell", "step", "time")
    return {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": [lon, lat]},
                "properties": {
                    "reading": i,
                    "robot": r,
                    "sensor": latent,
                    "value": v,
                    "cell": c,
                    "step": s,
                    "time": t,
                },
            }
            for i, (lon, lat, r, v, c, s, t) in enumerate(
                zip(*(log[k].tolist() for k in cols), strict=True)
            )
        ],
    }


def _last_reading(path: Path) -> int | None:
    """The ``reading`` index of the file's last feature (−1 with none); None if the file
    is missing or not one this module wrote."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            head = fh.read(len(_HEAD))
            fh.seek(max(size - 65536, 0))
            tail = fh.read().decode("utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    if head.decode("utf-8", "replace") != _HEAD or not tail.endswith(_TAIL):
        return None
    lines = tail[: -len(_TAIL)].rsplit("\n", 1)
    last = lines[-1].rstrip(",")
    if last == "":
        return -1 if size == len(_HEAD) + len(_TAIL) else None
    try:
        return int(json.loads(last)["properties"]["reading"])
    except (ValueError, KeyError, TypeError):
        return None


def _write_samples(path: Path, log, names: list[str], full: bool) -> None:
    n = len(log)
    last = None if full else _last_reading(path)
    if last is not None and last == n - 1:
        return
    if last is None or last >= n:
        text = _HEAD + ",\n".join(_sample_lines(log, names, 0)) + _TAIL
        atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))
        return
    more = ",\n".join(_sample_lines(log, names, last + 1))
    glue = ",\n" if last >= 0 else ""

    def write(p: Path) -> None:
        shutil.copyfile(path, p)
        with open(p, "r+b") as fh:
            fh.seek(-len(_TAIL), os.SEEK_END)
            fh.truncate()
            fh.write((glue + more + _TAIL).encode("utf-8"))

    atomic_write(path, write)


def _write_belief(path: Path, session, steps: int) -> None:
    world = session.model.world
    history = session.history[:steps]
    if history:
        h = session.latent_history(history)
        when = h["steps"]
    else:  # nothing planned yet: the prior
        b, now = session.belief, session.belief.mapped()
        h = session.latent_history([(0, b.zmean()[0], b.zvar()[0], now.mean[0], now.var[0])])
        when = h["steps"]
    write_netcdf(path, world.grid, world.survey.crs, when, physical_history(world, h))

"""A session as a folder that survives ``kill -9`` and reboots.

::

    SESSION_DIR/
      session.json      what the session is (schema, team, starts, planner, seed); fixed
      model/            a copy of the model it plans on
      readings.csv      append-only log of the accepted readings
      state.json        derived state: step, waypoints, the planner's stream, and how
                        many bytes of the log are committed (the commit point)
      next.geojson      each robot's next waypoint
      plans/robot-<i>.plan, plans/robot-<i>.waypoints
      maps/             GeoTIFF rasters of the belief, tracks and readings as GeoJSON,
                        belief.nc over the steps (aslap.gis)

A step appends its readings to the log (and syncs it), then replaces ``state.json``
atomically, then rewrites the derived files from the state. Interrupted before the state
is replaced, the step leaves the log longer than the committed length: the tail is
ignored and cut off by the next step, so the previous state stands and the same command
gives the same result. Interrupted after, every reading of the rerun is a duplicate, and
the rerun only rewrites the derived files from the state. The belief is rebuilt on open
by taking the logged readings again in their original batches (identical arithmetic),
so nothing but the log needs to be kept to resume.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from aslap import __version__
from aslap.belief.fields import FormRule
from aslap.config import MissionConfig, to_dict
from aslap.errors import InputError
from aslap.field.formats import dumps, fence_polygons, qgc_plan, qgc_wpl, waypoints_geojson
from aslap.field.model import MANIFEST, Model
from aslap.field.readings import read_readings
from aslap.field.session import LOG_COLUMNS, Session, TellReport, _dtype
from aslap.io import atomic_write, clear_temporaries

SCHEMA = 1
KIND = "aslap-session"
LOG = "readings.csv"
STATE = "state.json"
META = "session.json"


def _write_json(path: Path, doc: dict) -> None:
    atomic_write(path, lambda p: p.write_text(dumps(doc), encoding="utf-8"))


def new_session(folder: str | Path, model_dir: str | Path, **create) -> Session:
    """Create ``folder`` (absent or empty) holding a new session on the model in
    ``model_dir``; ``create``: :meth:`Session.create`'s arguments but the model."""
    folder = Path(folder)
    model = Model.load(model_dir)
    session = Session.create(model, **create)
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise InputError(f"--out {folder}: exists and is not an empty folder; choose another")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {folder}: cannot create the folder ({exc.strerror})") from None
    dest = folder / "model"
    dest.mkdir()
    manifest = json.loads((Path(model_dir) / MANIFEST).read_text(encoding="utf-8"))
    shutil.copyfile(Path(model_dir) / manifest["arrays"]["file"], dest / manifest["arrays"]["file"])
    shutil.copyfile(Path(model_dir) / MANIFEST, dest / MANIFEST)
    meta = {
        "kind": KIND,
        "schema": SCHEMA,
        "aslap_version": __version__,
        "model_source": str(Path(model_dir).resolve()),
        "team": [[name, k] for name, k in session.team_spec],
        "start_cells": session.start_cells.tolist(),
        "seed": session.seed,
        "mission": to_dict(session.config),
        "form_rule": dataclasses.asdict(session.rule),
    }
    _write_json(folder / META, meta)
    atomic_write(folder / LOG, lambda p: p.write_text(",".join(LOG_COLUMNS) + "\n"))
    _commit(folder, session, (folder / LOG).stat().st_size)
    return session


def _load_json(path: Path, what: str) -> dict:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path.parent}: not a session folder (no {path.name})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: damaged {what} ({exc})") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: damaged {what}")
    return doc


def open_session(folder: str | Path) -> tuple[Session, dict]:
    """The session saved in ``folder``, as it was after its last complete step, and its
    state document."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such session folder")
    meta = _load_json(folder / META, "session file")
    if meta.get("kind") != KIND or not isinstance(meta.get("schema"), int):
        raise InputError(f"{folder}: {META} is not an aslap session")
    if meta["schema"] > SCHEMA:
        raise InputError(
            f"{folder}: written by a newer aslap (session schema {meta['schema']}; this aslap "
            f"{__version__} reads up to {SCHEMA}); upgrade aslap"
        )
    state = _load_json(folder / STATE, "session state")
    model = Model.load(folder / "model")
    try:
        mission = dict(meta["mission"])
        config = MissionConfig(**mission)
        team = [(str(a), int(b)) for a, b in meta["team"]]
        rule = FormRule(**meta["form_rule"])
        session = Session(
            model, team, np.array(meta["start_cells"]), config, int(meta["seed"]), rule
        )
        with open(folder / LOG, "rb") as fh:
            committed = fh.read(int(state["log_bytes"]))
        log = pd.read_csv(io.BytesIO(committed), dtype={c: _dtype(c) for c in LOG_COLUMNS})
        if list(log.columns) != list(LOG_COLUMNS) or len(log) != int(state["log_rows"]):
            raise ValueError(f"{LOG} does not match {STATE}")
        session.replay_log(log)
        session.steps = int(state["step"])
        session.waypoints = np.array(state["waypoints"], dtype=np.int64)
        session.gains = np.array(state["gains"], dtype=np.float64)
        session.plan_rng.bit_generator.state = state["plan_rng"]
    except (KeyError, TypeError, ValueError, OSError, pd.errors.ParserError) as exc:
        raise InputError(f"{folder}: damaged session ({type(exc).__name__}: {exc})") from None
    return session, state


def step_session(
    folder: str | Path, readings: str | Path | pd.DataFrame
) -> tuple[Session, TellReport, tuple[str, ...]]:
    """Take in readings (a CSV file, or a table) and plan the next waypoints (see the
    module notes); returns the session, what was done with the readings, and notes on
    how the file was read. Bad input raises before anything is written."""
    folder = Path(folder)
    session, state = open_session(folder)
    if isinstance(readings, pd.DataFrame):
        frame, notes, label = readings, (), "readings"
    else:
        frame, notes = read_readings(readings, session.team.n_robots)
        label = str(readings)
    report = advance(folder, session, state, frame, label)
    return session, report, notes


def advance(
    folder: Path, session: Session, state: dict, frame: pd.DataFrame, label: str
) -> TellReport:
    """One step of an open session: tell, ask and commit (``state`` is updated)."""
    report = session.tell(frame, label)
    if report.accepted:
        session.ask()
        new = session.log.iloc[-report.accepted :]
        size = int(state["log_bytes"])
        with open(folder / LOG, "r+b") as fh:
            fh.truncate(size)  # an interrupted step's uncommitted tail
            fh.seek(size)
            fh.write(new.to_csv(header=False, index=False).encode())
            fh.flush()
            os.fsync(fh.fileno())
            size = fh.tell()
        state.update(_commit(folder, session, size))
    else:
        write_outputs(folder, session)
    return report


def _commit(folder: Path, session: Session, log_bytes: int) -> dict:
    state = {
        "kind": "aslap-session-state",
        "step": session.steps,
        "batches": session.batches,
        "log_rows": session.n_readings,
        "log_bytes": int(log_bytes),
        "waypoints": session.waypoints.tolist(),
        "gains": session.gains.tolist(),
        "position": session.position.tolist(),
        "plan_rng": session.plan_rng.bit_generator.state,
    }
    _write_json(folder / STATE, state)
    write_outputs(folder, session)
    return state


def write_outputs(folder: Path, session: Session) -> None:
    """next.geojson, the per-robot Plan and WPL files and the maps, from the session's
    state (first clearing what writes killed part way left behind)."""
    for place in (folder, folder / "plans", folder / "maps"):
        clear_temporaries(place)
    model = session.model
    rows = session.waypoint_table().to_dict("records")
    _write_json(folder / "next.geojson", waypoints_geojson(rows, session.steps))
    plans = folder / "plans"
    plans.mkdir(exist_ok=True)
    fence = fence_polygons(model)
    acceptance = 0.5 * min(model.world.grid.cell)
    hlat, hlon = model.cell_degrees(session.position)
    for r in rows:
        i = int(r["robot"])
        home, wp = (float(hlat[i]), float(hlon[i])), (float(r["lat"]), float(r["lon"]))
        _write_json(plans / f"robot-{i}.plan", qgc_plan(home, wp, acceptance, fence))
        text = qgc_wpl(home, wp, acceptance)
        atomic_write(plans / f"robot-{i}.waypoints", lambda p, t=text: p.write_text(t))
    from aslap.gis import write_session_maps

    write_session_maps(folder / "maps", session)
